# mrclam.yaml with the correlated odometry bias of models.odometry_bias chosen by the data first (empirical
# Bayes): for each robot the Laplace log evidence of the white model and of a bias of sd 1, 2 or 4 step sds with
# step correlation 0.9, 0.97 or 0.99 (about 10, 30 or 100 steps; no truth used), then every method runs with
# the best (the filters and GTSAM with its white part: their motion models have no bias state).
data:
  mrclam: {path: ../shared/data/mrclam/MRCLAM_Dataset1, robot: [1, 2, 3, 4, 5], max_sightings: 300}
noise_fit:
  odometry_bias: [[0, 0], [1, 0.9], [1, 0.97], [1, 0.99], [2, 0.9], [2, 0.97], [2, 0.99], [4, 0.9], [4, 0.97], [4, 0.99]]
baselines: {ekf: true, rbpf: {particles: [1000], proposal: motion}, map: true, gtsam: true}
targets: {coverage_95_each_min: 0.80, rmse_over_gtsam_max: 1.1}
