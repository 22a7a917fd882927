"""Kernels made of several move types, with counts per move type (the core's Info shape).

A *move* is a pure function ``step(state, *randomness) -> (state, MoveInfo)`` that
takes its random numbers explicitly (so a NumPy reference fed the same numbers can
replay it); :func:`kernel` turns it into a blackjax-style ``(key, state) -> (state,
info)`` kernel with a function that draws those numbers.  Infos of different moves
share one shape, ``(n_moves, *chains)`` per field, so a sweep made of several moves
sums them (:func:`scan_moves`) and a runner counts them like the single-site
kernel's ``SweepInfo`` (move type first).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from .base import Info

__all__ = ["MoveInfo", "move_info", "zero_info", "add_info", "scan_moves", "kernel"]


#: Counts per move type, each field ``(n_moves, *chains)``: the core's ``base.Info`` with ``candidates`` set
#: (places a move could have been tried; a blocked move skips candidates it cannot update exactly, so
#: ``proposed <= candidates``).
MoveInfo = Info


def move_info(move: int, n_moves: int, accepted, proposed, candidates) -> MoveInfo:
    """A MoveInfo whose row ``move`` holds the given counts (broadcast to one ``(*chains,)`` shape), the other
    rows zero."""
    if not 0 <= move < n_moves:
        raise ValueError(f"move must be in [0, n_moves = {n_moves}), got {move}")

    def row(x):  # elementwise (fuses with the sum of a scan of moves), not a scatter
        hot = (jnp.arange(n_moves) == move).reshape((n_moves,) + (1,) * x.ndim)
        return jnp.where(hot, x[None], jnp.zeros((), x.dtype))

    counts = jnp.broadcast_arrays(jnp.asarray(accepted), jnp.asarray(proposed), jnp.asarray(candidates))
    return MoveInfo(*(row(x) for x in counts))


def zero_info(n_moves: int, chain_shape: tuple, dtype=jnp.int32) -> MoveInfo:
    z = jnp.zeros((n_moves,) + tuple(chain_shape), dtype)
    return MoveInfo(z, z, z)


def add_info(a, b):
    """Field-wise sum of two infos (any pytree of arrays)."""
    return jax.tree_util.tree_map(jnp.add, a, b)


def scan_moves(step: Callable, state, xs, info, accumulate: Callable = add_info):
    """Apply ``step(state, *x) -> (state, info)`` for each ``x`` of ``xs`` in turn; returns (state, summed info).

    accumulate(total, info, x) -> total: how a step's info joins the running total (default: the field-wise
    sum; a move whose info is the counts of one site can scatter them into a per-site total instead)."""

    def body(carry, x):
        st, tot = carry
        st, inf = step(st, *x)
        return (st, add_info(tot, inf) if accumulate is add_info else accumulate(tot, inf, x)), None

    return jax.lax.scan(body, (state, info), xs)[0]


def kernel(step: Callable, draw: Callable) -> Callable:
    """``(key, state, params=None) -> step(state, *draw(key, state))``: a move with its randomness drawn from a
    key, as a kernel of the core's contract (``base``; a move with nothing to tune ignores ``params``)."""

    def k(key, state, params=None):
        return step(state, *draw(key, state))

    return k
