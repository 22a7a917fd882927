"""The types and constants shared by the ownership likelihood (:mod:`.ownership`, JAX) and its NumPy
oracles (:mod:`.ownership_numpy`): the data and parameter pytrees, the delay families and the edge kinds.
Re-exported by :mod:`.ownership`."""

from __future__ import annotations

import math
from typing import NamedTuple

import jax

FAMILIES = ("truncnorm", "gamma")
# edge kinds returned by edge_terms
KIND_EMPTY, KIND_START, KIND_END, KIND_DIRECT, KIND_OUTLIER = 0, 1, 2, 3, 4
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_GAMMA_DT_FLOOR = 1e-6


class OwnershipData(NamedTuple):
    """Observations as arrays (a pytree): ``times`` (n,) sorted, relative to the first; ``sensor`` (n,) int32."""

    times: jax.Array
    sensor: jax.Array


class OwnershipParams(NamedTuple):
    """theta: ``A`` (M+1, M+1), SS = row/column M; ``mu``, ``sd`` (M, M) delay mean/sd per edge; ``ln_ssl``."""

    A: jax.Array
    mu: jax.Array
    sd: jax.Array
    ln_ssl: jax.Array


def _check_family(family):
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
