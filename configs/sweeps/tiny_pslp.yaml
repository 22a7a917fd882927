# A tiny PSLP sweep (tests and the overhead measurement in docs/sweeps.md): 2 particle counts x 2 seeds
# of an 8-sensor network with a very small budget, no figures.
#   python -m experiments.pslp configs/sweeps/tiny_pslp.yaml --out runs/tiny_pslp
name: tiny_pslp
seed: 5
trials: 1
data:
  n_sensors: 8
  n_beacons: 4
algorithm:
  name: iterative
  n_particles: 4
  sensors_per_iteration: 4
  sweeps_per_stage: 60
  final_sweeps: 20
  n_draws: 4
  thin: 1
output:
  plots: false
  ideal: false
sweep:
  grid: {algorithm.n_particles: [4, 6]}
  seeds: 2
