# Issue 16, target 1: 1,000 sensors at the issue's density (200 sensors per 200 x 200, so the side is
# 200 sqrt(1000 / 200) = 447.2), sensing range 50, 4 beacons near the centre (beacon_spread [15, 35],
# scaled by area / 100 as the simulator does), 5 seeded networks.
#   nice -n 10 python -m experiments.pslp configs/pslp/scale_1k.yaml --out runs/scale_1k
# Settings chosen from the budget before any run (5 minutes per network on 2 cores): the MDS-MAP + MAP
# start (~40-80 s), the Laplace factor (~6 s), then one all-data stage.  Single-site sweeps alone do not mix the
# slow, network-wide distortion modes (earlier settings, 2,000 sweeps: split R-hat ~1.7, two networks' coverage
# below 0.85, and the same from the truth), so every sweep ends with one whole-network HMC trajectory
# (laplace_moves: 1; 8 leapfrog steps of a step size tuned to 65% acceptance, the Laplace covariance at the MAP
# point as mass matrix: one trajectory crosses ~1-2 standard deviations of every direction, i.e. about one
# independent draw).  Measured costs at this size, 20 particles, one network, idle machine: a coloured sweep
# with its patch moves ~70 ms, an HMC trajectory ~500 ms; so ~260 sweeps (~150 s) fit beside the start:
# 60 tuning sweeps + 100 burn-in + 50 draws x 2.
name: scale_1k
seed: 1601
trials: 5
data:
  n_sensors: 1000
  n_beacons: 4
  area: 447.2
  sensing_range: 50.0
  directional: true
  beacon_spread: [15.0, 35.0]
  anchor_layout: centre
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
