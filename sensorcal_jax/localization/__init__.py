"""Localization, one room per chapter with no import between them.

- :mod:`.range`: Ch.6 range-only PSLP, a weighted least-squares baseline, CRLB and the chapter's figures;
- :mod:`.robot`: Ch.7 robot-assisted localization (the MCMC, its filters and the MCMC-corrected EKF).
"""

from .range import LeastSquaresResult, PSLPSettings, RangePosterior, least_squares_localize, localize, localize_batch
from .robot import RobotPosterior, RobotSettings, corrected_ekf, ekf_localize, localize_robot, rbpf_localize

__all__ = [
    "PSLPSettings",
    "localize",
    "localize_batch",
    "RangePosterior",
    "LeastSquaresResult",
    "least_squares_localize",
    "RobotSettings",
    "localize_robot",
    "RobotPosterior",
    "ekf_localize",
    "rbpf_localize",
    "corrected_ekf",
]
