# mrclam.yaml with the noise scale chosen by the data first (empirical Bayes): for each robot, the Laplace log
# evidence over odometry sd factors 0.5/1/2/3 x sighting sd factors 1/2 of the documented model (no truth used;
# the grid of `python -m experiments.robot_evidence`), then every method runs with the best one.
data:
  mrclam: {path: ../shared/data/mrclam/MRCLAM_Dataset1, robot: [1, 2, 3, 4, 5], max_sightings: 300}
noise_fit: {odometry: [0.5, 1.0, 2.0, 3.0], measurement: [1.0, 2.0]}
baselines: {ekf: true, rbpf: {particles: [1000], proposal: motion}, map: true, gtsam: true}
targets: {coverage_95_each_min: 0.80, rmse_over_gtsam_max: 1.1}
