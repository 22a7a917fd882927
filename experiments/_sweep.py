"""Moved to :mod:`sensorcal_jax.runs.sweep`; this forward keeps ``from experiments._sweep import ...`` working."""

from sensorcal_jax.runs.sweep import (
    ENGINE_KEYS,
    Point,
    apply_overrides,
    check_keys,
    derive_seed,
    expand,
    parse_set,
    point_id,
    set_dotted,
    split_sweep,
)

__all__ = [
    "ENGINE_KEYS",
    "Point",
    "parse_set",
    "set_dotted",
    "apply_overrides",
    "split_sweep",
    "expand",
    "derive_seed",
    "check_keys",
    "point_id",
]
