# Issue 16, target 1, second layout: 2% of the sensors as anchors on a grid (20 anchors), otherwise as
# scale_1k.yaml (1,000 sensors, side 447.2, sensing range 50, 5 seeded networks, the same budget reasoning).
#
#   nice -n 10 python -m experiments.pslp configs/pslp/scale_1k_grid.yaml --out runs/scale_1k_grid
# Settings chosen from the budget before any run (5 minutes per network on 2 cores): the MDS-MAP + MAP
# start (~40-80 s), the Laplace factor (~6 s), then one all-data stage.  Single-site sweeps alone do not mix the
# slow, network-wide distortion modes (scale_1k.yaml at its earlier settings, 2,000 sweeps: split R-hat ~1.7, coverage
# below 0.85, and the same from the truth), so every sweep ends with one whole-network HMC trajectory
# (laplace_moves: 1; 8 leapfrog steps of a step size tuned to 65% acceptance, the Laplace covariance at the MAP
# point as mass matrix: one trajectory crosses ~1-2 standard deviations of every direction, i.e. about one
# independent draw).  Measured costs at this size, 20 particles, one network, idle machine: a coloured sweep
# with its patch moves ~70 ms, an HMC trajectory ~500 ms; so ~260 sweeps (~150 s) fit beside the start:
# 60 tuning sweeps + 100 burn-in + 50 draws x 2.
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
  final_sweeps: 100
  n_draws: 50
  thin: 2
  sweep: coloured
  patch_moves: 0.01
  patch_radius: 1
  laplace_moves: 1
  laplace_steps: 8
output:
  plots: false
  ideal: false
  posterior_draws: 20
targets:
  rmse_over_crlb_max: 1.2
  coverage_90_min: 0.85
  coverage_90_max: 0.95
