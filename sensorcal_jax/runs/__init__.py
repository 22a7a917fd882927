"""The driver framework: command line, config loading and settings, sweeps, executors, the run store, and
writing and reading run folders.

Modules import one way, each only from those before it (none imports JAX)::

    config      ConfigError, load_config, merge_defaults, check_type, json_default, print_checks
    settings    frozen dataclasses declaring each driver's config sections; validation; docs/configs.md
    targets     a config's ``targets:`` list checked against a summary by one function
    sweep       --set parsing, the sweep: block, its points and derived seeds
    store       the run store of a sweep (points.csv, point.json), provenance, ``compare``
    folder      write_run_folder: config.resolved.yaml, summary.json, provenance.json of every driver
    warn        a run's warnings: caught, kept in the summary, printed once each (a sweep: counted per kind)
    executors   a sweep's points run locally or on Dask
    cli         the shared command line and ``run_driver``, every driver's main
    load        load_run, Run, Sweep, RunError: a run folder read back in a notebook

``python -m sensorcal_jax.runs compare A/points.csv B/points.csv`` compares two sweep tables;
``python -m sensorcal_jax.runs docs > docs/configs.md`` regenerates the config reference.
Names are imported on first use, so ``import sensorcal_jax.runs`` stays cheap.
"""

from __future__ import annotations

import importlib

_NAMES = {
    # load: a run folder read back
    "load_run": "load",
    "Run": "load",
    "Sweep": "load",
    "RunError": "load",
    "PosteriorCloud": "load",
    "FILES": "load",
    "ellipse_axes": "load",
    # config
    "ConfigError": "config",
    "load_config": "config",
    "run_folder": "config",
    "merge_defaults": "config",
    "check_type": "config",
    "json_default": "config",
    "enable_compile_cache": "config",
    "print_aggregate": "config",
    "print_checks": "config",
    # the rest of the framework
    "write_run_folder": "folder",
    "add_warning": "warn",
    "RunStore": "store",
    "compare_tables": "store",
    "run_sweep": "executors",
    "Driver": "cli",
    "driver_parser": "cli",
    "run_driver": "cli",
}
_MODULES = ("config", "settings", "targets", "sweep", "store", "folder", "warn", "executors", "cli", "load")

__all__ = list(_NAMES)


def __getattr__(name):
    if name in _NAMES:
        return getattr(importlib.import_module(f".{_NAMES[name]}", __name__), name)
    if name in _MODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_NAMES) | set(_MODULES))
