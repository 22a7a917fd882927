# MRCLAM Dataset 1, robot 1, first 300 landmark sightings (239 poses, 11 landmarks), the loader's documented
# noise model; scored after a rigid alignment to the ground truth (landmarks 11 and 17 exchanged).
# Target: posterior-mean aligned RMSE within 1.1x GTSAM's batch ML on the same data and noise model, and the
# 95% ellipses covering at least 80% of the landmarks seen.
data:
  mrclam: {path: ../shared/data/mrclam/MRCLAM_Dataset1, robot: 1, max_sightings: 300}
baselines: {ekf: true, rbpf: {particles: [1000], proposal: motion}, map: true, gtsam: true}
targets: {coverage_95_min: 0.80, rmse_over_gtsam_max: 1.1}
