"""Deprecated alias of :mod:`sensorcal_jax.localization.range.initial_map` (issue 27), for one release."""

from .._deprecated import alias

_new, __getattr__, __dir__, __all__ = alias(__name__)
