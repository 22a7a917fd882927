# Plaza2 (CMU, range-only: a vehicle ranging to 4 UWB beacons), the whole log, beacons from nothing: the
# range-only pipeline (keyframed odometry, per-beacon range offsets, a range scale, a heading bias, AR(1)
# Student-t or Gaussian range errors, the noise model chosen by the Laplace evidence), scored against GPS and
# the surveyed beacons after a rotation + translation.  Issue 25's numbers as checks.
name: robot-plaza2
data:
  plaza: {path: ../shared/data/plaza2, name: Plaza2}
noise: {level: moderate}
targets:
  - {name: sensor_rmse_max, metric: sensor_rmse, max: 1.0}
  - {name: ate_max, metric: ate, max: 1.55}
  - {name: coverage_95_poses_min, metric: coverage_95_poses, min: 0.8}
  - {name: sensors_inside_95_min, metric: n_sensors_inside_95, min: 3}
  - {name: runtime_s_max, metric: runtime_s, max: 300}
