"""Localization, one room per chapter with no import between them.

- :mod:`.range`: Ch.6 range-only PSLP, a weighted least-squares baseline, CRLB and the chapter's figures;
- :mod:`.robot`: Ch.7 robot-assisted localization (the MCMC, its filters and the MCMC-corrected EKF).
"""

from .._lazy import lazy_exports
from . import range as _range  # its __init__ is lazy too: importing it loads no JAX

# name -> room, imported on first use, so that ``import sensorcal_jax.localization.range.metrics`` stays JAX-free
# (NumPy, SciPy) as it was at the top level; the range room's names are its own ``__all__``
_ROBOT = ("RobotSettings", "localize_robot", "RobotPosterior", "ekf_localize", "rbpf_localize", "corrected_ekf")
_EXPORTS = {**dict.fromkeys(_range.__all__, "range"), **dict.fromkeys(_ROBOT, "robot")}

__all__ = list(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)
