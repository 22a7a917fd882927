"""Chains, particles or trials across several devices: one axis of an array pytree over a 1-D device mesh.

The samplers are jitted functions of their state arrays, so placing those arrays with a
:class:`jax.sharding.NamedSharding` is all it takes: GSPMD partitions the compiled program from the input
shardings (each device runs its own chains; cross-chain reductions become all-reduces), and the outputs keep
the sharding, so the next call of a loop gets sharded inputs too.

The rule (:func:`shard_axis`):

* one device (the usual CPU run): a no-op, the pytree is returned as it is;
* several devices and the axis' size divisible by their number: every leaf that has the axis with that
  size is placed with ``NamedSharding(mesh, P(None, ..., "chains", ...))`` over a 1-D mesh of all local
  devices; the other leaves (scalars, per-site arrays) are replicated over the mesh;
* ``SENSORCAL_SHARDING=off`` in the environment: a no-op as on one device (several CPU host devices share
  the same cores, and there the sharded PSLP stage ran 4-5x slower than the single-device one: see
  docs/sweeps.md, "Several devices");
* several devices and the size *not* divisible: nothing is sharded (the arrays stay where they are, so the
  run is the single-device one) and a warning is issued once per (what, size, device count).  No padding:
  padded chains would enter every cross-chain statistic (R-hat, pooled acceptance, the M-step's pooled
  samples) and change the results.

Tested on CPU with ``XLA_FLAGS=--xla_force_host_platform_device_count=2`` (tests/test_sharding.py): the
arrays span both devices and the samplers' results equal the single-device run for the same keys.
"""

from __future__ import annotations

import functools
import os
import warnings

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

__all__ = ["device_mesh", "shard_axis", "n_devices", "is_sharded"]

_WARNED: set = set()


def n_devices() -> int:
    """The number of local devices JAX sees (``jax.local_device_count()``); 1 when ``SENSORCAL_SHARDING=off``."""
    if os.environ.get("SENSORCAL_SHARDING", "on").strip().lower() in ("off", "0", "false", "no"):
        return 1
    return jax.local_device_count()


@functools.lru_cache(maxsize=8)
def _mesh(name: str, n: int) -> Mesh:
    return Mesh(np.asarray(jax.local_devices()[:n]), (name,))


def device_mesh(name: str = "chains") -> Mesh | None:
    """A 1-D :class:`~jax.sharding.Mesh` of all local devices with axis ``name``; None on one device."""
    n = n_devices()
    return None if n < 2 else _mesh(name, n)


def _warn_once(what, size, n):
    k = (what, size, n)
    if k not in _WARNED:
        _WARNED.add(k)
        warnings.warn(
            f"sharding: {what} has {size} along the sharded axis, not divisible by the {n} devices; "
            f"not sharded (runs as on one device)",
            RuntimeWarning,
            stacklevel=3,
        )


def shard_axis(tree, axis: int = -1, *, size: int | None = None, name: str = "chains", what: str = "the chains"):
    """Place ``tree`` with axis ``axis`` (negative counts from the end) split over all local devices.

    ``size``: the length of that axis (default: the first leaf's); only leaves with that length there are
    split, the rest replicated.  A no-op on one device, and when ``size`` is not divisible by the number of
    devices (then a warning, once).  Inside a trace (``jit``) the placement is a sharding constraint."""
    leaves = jax.tree_util.tree_leaves(tree)
    n = n_devices()
    if n < 2 or not leaves:
        return tree
    if size is None:
        first = leaves[0]
        if np.ndim(first) == 0 or not -np.ndim(first) <= axis < np.ndim(first):
            raise ValueError(f"shard_axis: the first leaf has shape {np.shape(first)}, no axis {axis}")
        size = int(np.shape(first)[axis])
    if size % n:
        _warn_once(what, size, n)
        return tree
    mesh = _mesh(name, n)

    def place(x):
        shape = np.shape(x)
        nd = len(shape)
        if nd and -nd <= axis < nd and shape[axis] == size:
            spec = [None] * nd
            spec[axis % nd] = name
            s = NamedSharding(mesh, PartitionSpec(*spec))
        else:
            s = NamedSharding(mesh, PartitionSpec())
        if isinstance(x, jax.core.Tracer):
            return jax.lax.with_sharding_constraint(x, s)
        return jax.device_put(x, s)

    return jax.tree_util.tree_map(place, tree)


def is_sharded(x) -> bool:
    """Whether the array ``x`` is split over more than one device (not replicated, not on one)."""
    s = getattr(x, "sharding", None)
    return s is not None and len(s.device_set) > 1 and not s.is_fully_replicated
