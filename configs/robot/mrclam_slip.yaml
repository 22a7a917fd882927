# mrclam.yaml with the odometry model chosen by the data first (empirical Bayes, no truth used): for each robot
# the Laplace log evidence of the white model, of the correlated bias of models.odometry_bias (sd 1, 2, 4 step
# sds x correlation 0.9, 0.97, 0.99, the grid of mrclam_bias.yaml) and of the slip-aware scale mixture of
# models.odometry_slip (slip rate p 0.02, 0.05, 0.1, 0.2 x slip size k 3, 5, 10 nominal sds; the grid fixed
# before any run), then every method runs with the best (the filters and GTSAM with its white part).  The
# mixture's Laplace evidence is approximate (models.odometry_slip; tests/test_robot_odometry_slip.py checks its
# ranking against importance sampling on a small simulated log).
data:
  mrclam: {path: ../shared/data/mrclam/MRCLAM_Dataset1, robot: [1, 2, 3, 4, 5], max_sightings: 300}
noise_fit:
  odometry_bias: [[0, 0], [1, 0.9], [1, 0.97], [1, 0.99], [2, 0.9], [2, 0.97], [2, 0.99], [4, 0.9], [4, 0.97], [4, 0.99]]
  odometry_slip: [[0.02, 3], [0.02, 5], [0.02, 10], [0.05, 3], [0.05, 5], [0.05, 10], [0.1, 3], [0.1, 5], [0.1, 10], [0.2, 3], [0.2, 5], [0.2, 10]]
baselines: {ekf: true, rbpf: {particles: [1000], proposal: motion}, map: true, gtsam: true}
targets: {coverage_95_each_min: 0.80, rmse_over_gtsam_max: 1.1}
