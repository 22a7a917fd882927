"""Localization: Ch.6 range-only PSLP, and a weighted least-squares baseline."""
from .baselines import LeastSquaresResult, least_squares_localize
from .posterior import RangePosterior
from .pslp import PSLPSettings, localize, localize_batch

__all__ = ["PSLPSettings", "localize", "localize_batch", "RangePosterior", "LeastSquaresResult",
           "least_squares_localize"]
