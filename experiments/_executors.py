"""Moved to :mod:`sensorcal_jax.runs.executors`; this forward keeps ``from experiments._executors import ...``."""

from sensorcal_jax.runs.executors import execute_point, importable, run_dask, run_local, run_sweep

__all__ = ["execute_point", "run_local", "run_dask", "run_sweep", "importable"]
