# Thesis Fig. 6.3: 4 beacons + 40 sensors, unlimited range, 50 particles.  The thesis
# ran 200 trials (mean final error 2.34, final/beacon-only ratio 0.31, worst sensor
# < 5 units in 98% of networks); the issue asks for >= 50 trials within 15 minutes.
# Beacons "near the centre, one per quadrant" read literally: offsets U(5, 25) per axis.
# Worst sensor < 5: on these networks an exact sampler scores ~90%, not 98% (docs/results_ch6.md,
# Fig. 6.3), so the target is the exact-sampler expectation on the same networks minus
# 2 of its sd (output.ideal), not the thesis' figure.
#   python -m experiments.pslp configs/pslp/fig6_3.yaml
name: fig6_3
seed: 63
trials: 50
data:
  n_sensors: 40
  n_beacons: 4
  sensing_range: null
  directional: true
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
  worst_lt5_ideal_sd: 2
  rmse_over_crlb_max: 1.15
  coverage_90_min: 0.85
  coverage_90_max: 0.95
