# MRCLAM Dataset 1, each of robots 1-5 (one trial per robot), first 300 landmark sightings, the loader's
# documented noise model; scored after a rigid alignment to the ground truth (landmarks 11 and 17 exchanged).
# Target, for every robot: posterior-mean aligned RMSE within 1.1x GTSAM's batch ML on the same data and noise
# model, and the 95% ellipses covering at least 80% of the landmarks seen.
data:
  mrclam: {path: ../shared/data/mrclam/MRCLAM_Dataset1, robot: [1, 2, 3, 4, 5], max_sightings: 300}
baselines: {ekf: true, rbpf: {particles: [1000], proposal: motion}, map: true, gtsam: true}
targets: {coverage_95_each_min: 0.80, rmse_over_gtsam_max: 1.1}
