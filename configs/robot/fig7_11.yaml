# Figs. 7.8-7.11: 20 seeded 50-step runs through a 6-sensor network, moderate noise (Table 7.1), the thesis'
# relative-pose sightings.  Target: the MCMC's 90% credible ellipses cover the true sensors 80-97% of the
# time (pooled over trials and sensors); EKF and RBPF coverage reported beside it.
trials: 20
data:
  simulate: {n_sensors: 6, n_steps: 50, noise: moderate, kind: relative_pose}
baselines: {ekf: true, rbpf: {particles: [1000, 20000], proposal: motion}, map: true}
targets: {coverage_90_min: 0.80, coverage_90_max: 0.97}
