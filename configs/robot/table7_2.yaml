# Table 7.2: a 4-step path through a 3-sensor network, moderate noise (Table 7.1), the thesis' relative-pose
# sightings.  Generalized Hausdorff distance (95th quantile) of each baseline's sensor cloud to the MCMC cloud,
# in units of the MCMC cloud's own spread (M = 5 disjoint control sets of N = 480 samples, 10 comparisons).
# Target: RBPF approaching the MCMC cloud as K grows (within 3 sd at K = 20000), the EKF far off (> 20 sd).
data:
  simulate: {n_sensors: 3, n_steps: 4, noise: moderate, kind: relative_pose}
algorithm: {chunk_draws: 1000}   # >= M * N = 2400 pooled draws at the first stop check (4 restarts)
baselines: {ekf: true, rbpf: {particles: [1000, 5000, 10000, 20000], proposal: motion}, map: true, laplace: true}
hausdorff: true
targets:
  hausdorff_z_max: {rbpf_20000: 3}
  hausdorff_z_min: {ekf: 20}
