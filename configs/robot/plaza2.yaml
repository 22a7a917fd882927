# Plaza2 (CMU, range-only: a vehicle ranging to 4 UWB beacons), the whole log, beacons from nothing: the
# range-only pipeline (keyframed odometry, per-beacon range offsets, a range scale, a heading bias, AR(1)
# Student-t or Gaussian range errors, the noise model chosen by the Laplace evidence), scored against GPS and
# the surveyed beacons after a rotation + translation.  Issue 25's numbers as checks.
name: robot-plaza2
data:
  plaza: {path: ../shared/data/plaza2, name: Plaza2}
noise: {level: moderate}
targets_range: {sensor_rmse_max: 1.0, ate_max: 1.55, coverage_95_poses_min: 0.8, sensors_inside_95_min: 3, runtime_s_max: 300}
