# Issue 16, target 1: 1,000 sensors at the issue's density (200 sensors per 200 x 200, so the side is
# 200 sqrt(1000 / 200) = 447.2), sensing range 50, 4 beacons near the centre (beacon_spread [15, 35],
# scaled by area / 100 as the simulator does), 5 seeded networks.
#   nice -n 10 python -m experiments.pslp configs/pslp/scale_1k.yaml --out runs/scale_1k
# Settings chosen from the budget before any run (5 minutes per network on 2 cores): the MDS-MAP + MAP
# start (~30 s), then one all-data stage.  A sweep of 20 particles costs ~50-100 ms at this size
# (experiments.bench_scale, coloured ~ sequential on this CPU) and the patch moves (1% of the sensors
# per sweep, each a ~36-sensor ball) ~ +40%, so ~2,000 sweeps fit: 1,500 burn-in + 50 draws x 10.
# The slowest (low-frequency) distortion modes of a network ~9 ranges across need O(hops^2 x 10)
# sweeps for a single-site sampler, i.e. about this many: the budget, not a tuned number.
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
