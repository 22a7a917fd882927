"""Localization: Ch.6 range-only PSLP."""
from .posterior import RangePosterior
from .pslp import PSLPSettings, localize, localize_batch

__all__ = ["PSLPSettings", "localize", "localize_batch", "RangePosterior"]
