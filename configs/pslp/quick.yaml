# Smoke run (~30 s): 3 trials of a 12-sensor network with a small budget.
name: pslp-quick
seed: 1
trials: 3
data:
  n_sensors: 12
  n_beacons: 4
algorithm:
  name: iterative
  n_particles: 16
  sensors_per_iteration: 4
  sweeps_per_stage: 80
  final_sweeps: 60
  n_draws: 10
  thin: 2
