# Sensitivity of Fig. 6.3 to the beacon placement, which the thesis leaves at "near the centre of
# the grid, one in each quadrant".  fig6_3.yaml reads that as offsets U(5, 25) per axis from the
# centre (beacons inside the central 50 x 50); here the beacons sit around the quadrant centres,
# offsets U(15, 35).  Everything else, and the targets, as fig6_3.yaml, plus the thesis' own
# worst-sensor figure (>= 95%), which an exact sampler reaches with this placement.  NOT the specified
# geometry: a labelled alternative reading (see docs/results_ch6.md, Fig. 6.3).
#   python -m experiments.pslp configs/pslp/fig6_3_quadrant_beacons.yaml
name: fig6_3_quadrant_beacons
seed: 63
trials: 50
data:
  n_sensors: 40
  n_beacons: 4
  sensing_range: null
  directional: true
  beacon_spread: [15.0, 35.0]
measurement:
  kind: gaussian_sqrt
algorithm:
  name: iterative
  n_particles: 50
  sensors_per_iteration: 4
  sweeps_per_stage: 200
  final_sweeps: 200
  n_draws: 20
  thin: 5
targets:
  mean_error_max: 2.6
  final_initial_ratio_max: 0.35
  worst_lt5_min: 0.95
  worst_lt5_ideal_sd: 2
  rmse_over_crlb_max: 1.15
  coverage_90_min: 0.85
  coverage_90_max: 0.95
