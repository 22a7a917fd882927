# Fig. 7.16: the MCMC-corrected EKF (Ch.7 §4, Fig. 7.3) against the plain EKF on 10-sensor networks with moderate
# noise (Table 7.1), the thesis' relative-pose sightings; the MCMC corrects the EKF mean every 10 steps (§5.4).
# The thesis ran 100 trials and does not state the path length of Fig. 7.16 ("long path lengths"; Fig. 7.11's
# 6-sensor runs are 50 steps): here 30 seeded trials of 100 steps, chosen for a ~15-minute run on 2 cores.
# Each correction: 2 chains from the filter's path, windows of 5 sweeps: 4 tuning windows, a burn-in until a
# window does not raise the prefix log density (at most 200 sweeps), then 4 draws a window apart; the last draw
# of the better chain replaces the EKF mean (localization/robot/ekf_mcmc.py).  Chosen before the run; not tuned after.
# Targets (issue): the corrected EKF's final sensor error below the EKF's, and growing more slowly with path
# length (least-squares slope of the trial-mean error against the step, from the first correction on).
trials: 30
seed: 0
every_k: 10
data:
  simulate: {n_sensors: 10, n_steps: 100, noise: moderate, kind: relative_pose, area: 10.0}
algorithm: {n_restarts: 2, tune_windows: 4, window_sweeps: 5, burn_in: 200, chunk_draws: 4, max_draws: 4,
            thin: 1, init_spread: 0.0, block_moves: 10}
targets: {final_error_below_ekf: true, slope_below_ekf: true}
