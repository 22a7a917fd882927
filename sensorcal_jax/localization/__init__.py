"""Localization: Ch.6 range-only PSLP and a weighted least-squares baseline; Ch.7 robot-assisted localization
(the MCMC, its filters and the MCMC-corrected EKF)."""

from .baselines import LeastSquaresResult, least_squares_localize
from .ekf import ekf_localize
from .ekf_mcmc import corrected_ekf
from .posterior import RangePosterior
from .pslp import PSLPSettings, localize, localize_batch
from .rbpf import rbpf_localize
from .robot import RobotSettings, localize_robot
from .robot_posterior import RobotPosterior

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
