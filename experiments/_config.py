"""Moved to :mod:`sensorcal_jax.runs` (config loading: ``runs.config``; the command line: ``runs.cli``; the
provenance file: ``runs.folder``); this forward keeps ``from experiments._config import ...`` working."""

from sensorcal_jax.runs.cli import config_from_args, driver_parser, raw_from_args, run_driver
from sensorcal_jax.runs.config import (
    ConfigError,
    check_type,
    enable_compile_cache,
    json_default,
    load_config,
    merge_defaults,
    print_aggregate,
    print_checks,
)
from sensorcal_jax.runs.folder import write_provenance

__all__ = [
    "load_config",
    "merge_defaults",
    "check_type",
    "ConfigError",
    "driver_parser",
    "config_from_args",
    "json_default",
    "enable_compile_cache",
    "run_driver",
    "raw_from_args",
    "print_aggregate",
    "print_checks",
    "write_provenance",
]
