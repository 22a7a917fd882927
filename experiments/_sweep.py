"""Moved to :mod:`sensorcal_jax.runs.sweep`; this forward keeps ``from experiments._sweep import ...`` working."""

from sensorcal_jax.runs.sweep import *  # noqa: F403 -- the forward re-exports the module's public names
from sensorcal_jax.runs.sweep import __all__  # noqa: F401
