# Issue 16, target 1, second layout: 2% of the sensors as anchors on a grid (20 anchors), otherwise as
# scale_1k.yaml (1,000 sensors, side 447.2, sensing range 50, 5 seeded networks, the same budget reasoning).
#
#   nice -n 10 python -m experiments.pslp configs/pslp/scale_1k_grid.yaml --out runs/scale_1k_grid
# Settings chosen from the budget before any run (5 minutes per network on 2 cores): the MDS-MAP + MAP
# start (~30 s), then one all-data stage.  A sweep of 20 particles costs ~50-100 ms at this size
# (experiments.bench_scale, coloured ~ sequential on this CPU) and the patch moves (1% of the sensors
# per sweep, each a ~36-sensor ball) ~ +40%, so ~2,000 sweeps fit: 1,500 burn-in + 50 draws x 10.
# The slowest (low-frequency) distortion modes of a network ~9 ranges across need O(hops^2 x 10)
# sweeps for a single-site sampler, i.e. about this many: the budget, not a tuned number.
name: scale_1k_grid
seed: 1602
trials: 5
data:
  n_sensors: 1000
  area: 447.2
  sensing_range: 50.0
  directional: true
  anchor_layout: grid
  anchor_fraction: 0.02
measurement:
  kind: gaussian_sqrt
algorithm:
  name: standard
  start: map
  n_particles: 20
  final_sweeps: 1500
  n_draws: 50
  thin: 10
  sweep: coloured
  patch_moves: 0.01
  patch_radius: 1
output:
  plots: false
  ideal: false
  posterior_draws: 20
targets:
  rmse_over_crlb_max: 1.2
  coverage_90_min: 0.85
  coverage_90_max: 0.95
