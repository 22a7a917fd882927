# The main job: one simulated network of thesis Fig. 6.1 (4 beacons near the centre,
# 40 sensors on a 100 x 100 grid, unlimited range, sd = sqrt(distance)), iterative
# multi-particle MCMC with 50 particles.  ~1 minute on 2 CPU cores.
#   python -m experiments.pslp configs/pslp/default.yaml
name: pslp-default
seed: 0
trials: 1
data:
  n_sensors: 40
  n_beacons: 4
  area: 100.0
  sensing_range: null      # null = unlimited
  directional: true        # every node takes its own readings (r_ij, r_ji independent)
measurement:
  kind: gaussian_sqrt      # gaussian_sqrt | gaussian_const | gaussian_prop | lognormal
algorithm:
  name: iterative          # iterative | standard | random_order
  n_particles: 50
  sensors_per_iteration: 4
  sweeps_per_stage: 200
  final_sweeps: 200
  n_draws: 20
  thin: 5
