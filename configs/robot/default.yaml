# Ch.7 robot-assisted localization with the defaults: odometry-blocked, Rao-Blackwellized MCMC, 4 restarts
# from over-dispersed starts around the optax MAP, stopped when max PSRF over the sensors' x, y < 1.2;
# EKF, RBPF (1000 particles) and the MAP beside it.  Name other data under `data:` (one of):
#   data: {mrclam: {path: ../shared/data/mrclam/MRCLAM_Dataset1, robot: 1, max_sightings: 300}}
#   data: {folder: path/to/log}   # odometry.csv, sightings.csv[, truth_sensors.csv]
name: robot-default
data:
  simulate: {n_sensors: 6, n_steps: 50, noise: moderate, kind: relative_pose}   # the thesis' sightings
