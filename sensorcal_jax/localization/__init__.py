"""Localization, one room per chapter with no import between them.

- :mod:`.range`: Ch.6 range-only PSLP, a weighted least-squares baseline, CRLB and the chapter's figures;
- :mod:`.robot`: Ch.7 robot-assisted localization (the MCMC, its filters and the MCMC-corrected EKF).
"""

import importlib
import importlib.util

_EXPORTS = {
    # name -> room, imported on first use, so that ``import sensorcal_jax.localization.range.metrics`` stays
    # JAX-free (NumPy, SciPy) as it was at the top level
    "PSLPSettings": "range",
    "localize": "range",
    "localize_batch": "range",
    "RangePosterior": "range",
    "LeastSquaresResult": "range",
    "least_squares_localize": "range",
    "RobotSettings": "robot",
    "localize_robot": "robot",
    "RobotPosterior": "robot",
    "ekf_localize": "robot",
    "rbpf_localize": "robot",
    "corrected_ekf": "robot",
}

__all__ = list(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    if importlib.util.find_spec(f"{__name__}.{name}") is not None:  # a submodule not imported yet
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
