"""The summary keys every run of a chapter's sampler reports, for the tests that check a summary has them
(the sampler's own ``summary()`` and the driver's summary.json)."""

# RangePosterior.summary() and experiments.pslp's summary.json
RANGE_SUMMARY_KEYS = (
    "n_nodes",
    "n_particles",
    "n_proposals",
    "runtime_s",
    "posterior_mean",
    "posterior_cov",
    "sensor_mean",
    "sensor_cov",
    "mean_error",
    "worst_error",
    "rmse",
    "crlb_rmse",
    "coverage_90",
)

# RobotPosterior.summary() and experiments.robot's summary.json
ROBOT_SUMMARY_KEYS = ("n_steps", "n_sensors", "n_restarts", "psrf_max", "n_proposals", "runtime_s")
