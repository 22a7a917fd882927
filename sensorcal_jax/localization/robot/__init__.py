"""Ch.7: network localization with a mobile robot: the MCMC over path and sensor map, and its filters.

    from sensorcal_jax.localization.robot import RobotSettings, localize_robot
    post = localize_robot(log, settings=RobotSettings(), seed=0)

- ``sampler``: the MCMC (``localize_robot``, ``RobotSettings``; odometry blocking, Rao-Blackwellization,
  the whole-path Laplace block move); ``sampler_reference``: its default kernel step in plain NumPy;
- ``optimize``: the MAP path and map (optax L-BFGS); ``laplace``: the Laplace approximation of the path
  density (block moves, log evidence);
- ``posterior``: ``RobotPosterior``, the result that summarises, plots and saves itself;
- ``metrics``: generalized Hausdorff distance, rigid alignment, credible-ellipse coverage;
- filters and baselines: ``ekf`` (EKF-SLAM), ``rbpf`` (FastSLAM), ``ekf_mcmc`` (the MCMC-corrected
  EKF), ``gtsam_ml`` (GTSAM batch maximum likelihood), ``filters_reference`` (their NumPy loops);
- ``compare``: every method on one log, scored the same way.
"""

from ..._deprecated import moved_attribute
from .ekf import ekf_localize
from .ekf_mcmc import corrected_ekf
from .posterior import RobotPosterior
from .rbpf import rbpf_localize
from .sampler import RobotSettings, localize_robot

__all__ = [
    "RobotSettings",
    "localize_robot",
    "RobotPosterior",
    "ekf_localize",
    "rbpf_localize",
    "corrected_ekf",
]


def __getattr__(name):
    """The other names of the module this package was (``robot.py``), with a DeprecationWarning, for one release."""
    return moved_attribute(__name__, name)
