"""The one kernel contract of the MCMC core.

* A **kernel** is ``step(key, state, params) -> (state, info)``: ``params`` is what a runner tunes (proposal
  scales, a step size; ``None`` when there is nothing to tune), states and infos are NamedTuples (pytrees), so
  ``jax.vmap`` runs independent problems and ``lax.scan`` runs steps.
* A **state** is :class:`State` ``(position, logdensity)``, built by :func:`init`; positions keep the core's
  layout ``(n_sites, site_dim, *chains)`` (chains in the trailing axes), the log density ``(*chains,)``.
* An **info** is :class:`Info`: ``accepted`` and ``proposed`` counts with the move type first
  (``(n_moves, ...)``), ``candidates`` (places a move could have been tried; ``None`` where every place is
  tried) and ``extra``, an open slot for a move's own statistics (``None`` when it has none).
* :func:`metropolis` is the one accept/reject rule every kernel that accepts uses: a nan density is a
  rejection, an optional Hastings term, the selection broadcast over the leading (site) axes.
* :func:`compose` chains kernels into one: the key is split once per kernel, ``params`` split by a function
  (:func:`split_last`: all but the last entry to the first kernel, the last to the second), and the info is
  the tuple of the parts' infos.

Nothing here imports the rest of the package (``mcmc`` depends on nothing of ours).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

Array = jax.Array

__all__ = ["State", "Info", "init", "metropolis", "compose", "concat_infos", "split_last", "no_params", "Kernel"]

#: ``step(key, state, params) -> (state, info)``
Kernel = Callable[[Array, Any, Any], tuple]


class State(NamedTuple):
    """position: (n_sites, site_dim, *chains); logdensity: (*chains,) running value."""

    position: Array
    logdensity: Array


class Info(NamedTuple):
    """Statistics of one kernel step, move type first.

    accepted: (n_moves, ...) accepted Metropolis tests (e.g. ``(n_moves, n_sites, *chains)`` for a sweep,
      ``(n_moves, *chains)`` for a block move);
    proposed: tests made, same shape;
    candidates: places a move could have been tried (a blocked move skips candidates it cannot update exactly,
      so ``proposed <= candidates``), or ``None``;
    extra: a move's own statistics (any pytree), or ``None``.
    """

    accepted: Array
    proposed: Array
    candidates: Array | None = None
    extra: Any = None


def init(position: Array, logdensity_fn: Callable[[Array], Array]) -> State:
    """State of a ``(n_sites, site_dim, *chains)`` position; ``logdensity_fn(position) -> (*chains,)``."""
    position = jnp.asarray(position)
    if position.ndim < 2:
        raise ValueError(f"position must have shape (n_sites, site_dim, *chains); got shape {position.shape}")
    if not callable(logdensity_fn):
        raise ValueError(f"logdensity_fn must be callable, got {type(logdensity_fn).__name__}")
    logdensity = jnp.asarray(logdensity_fn(position), dtype=position.dtype)
    if logdensity.shape != position.shape[2:]:
        raise ValueError(
            f"logdensity_fn must return one value per chain, shape {position.shape[2:]}; got {logdensity.shape}"
        )
    return State(position, logdensity)


def metropolis(log_u, delta, new=None, current=None, log_hastings=None, valid=None):
    """The Metropolis-Hastings test, per chain: accept where ``log_u < delta + log_hastings``.

    log_u: (*chains,) log U(0, 1); delta: (*chains,) log-density change of the proposal (nan: rejected, as a
    density that cannot be evaluated); log_hastings: (*chains,) ``log q(x | x') - log q(x' | x)`` or ``None``
    (symmetric); valid: (*chains,) bool, a proposal that may be accepted at all (e.g. not a padding slot).
    new / current: proposal and current value with the chain axes trailing, e.g. ``(site_dim, *chains)`` for
    one site or ``(n_sites, site_dim, *chains)`` for the whole position; ``accept`` is broadcast over their
    leading axes.  Returns ``accept`` alone, or ``(where(accept, new, current), accept)`` when both are given.
    """
    ratio = delta if log_hastings is None else delta + log_hastings
    accept = log_u < jnp.where(jnp.isnan(delta), -jnp.inf, ratio)
    if valid is not None:
        accept = accept & valid
    if new is None and current is None:
        return accept
    if new is None or current is None:
        raise ValueError("metropolis: give both new and current, or neither")
    lead = jnp.ndim(new) - accept.ndim
    return jnp.where(accept.reshape((1,) * lead + accept.shape), new, current), accept


def split_last(params):
    """``params -> (params[:-1], params[-1])``: a sweep's per-site scales, then one move's scale."""
    return params[:-1], params[-1]


def no_params(n: int) -> Callable:
    """``params -> (params, None, ..., None)``: the first kernel takes ``params``, the other ``n - 1`` none."""
    return lambda params: (params,) + (None,) * (n - 1)


def concat_infos(infos) -> Info:
    """Infos of several kernels as one, their move types stacked (``accepted`` / ``proposed`` concatenated along
    the leading move axis; ``candidates`` too where every part has them, else ``None``; ``extra`` the tuple of
    the parts' extras, ``None`` where none has one)."""
    infos = tuple(infos)
    cat = lambda xs: jnp.concatenate(xs) if all(x is not None for x in xs) else None
    extra = tuple(i.extra for i in infos)
    return Info(
        cat([i.accepted for i in infos]),
        cat([i.proposed for i in infos]),
        cat([i.candidates for i in infos]),
        None if all(e is None for e in extra) else extra,
    )


def compose(*kernels: Kernel, split: Callable | None = None, join: Callable | None = None) -> Kernel:
    """One kernel that runs ``kernels`` in turn: ``(key, state, params) -> (state, (info_1, ..., info_n))``.

    The key is split into ``len(kernels)`` keys (``jax.random.split(key, n)``; kernel ``i`` gets key ``i``);
    ``split(params)`` gives each kernel its params (default: ``params`` is already a tuple with one entry per
    kernel; ``None`` gives every kernel ``None``).  ``join(infos)`` makes the tuple of infos one info (e.g.
    :func:`concat_infos`: the parts' move types stacked); default: the tuple itself.
    """
    if not kernels:
        raise ValueError("compose needs at least one kernel")
    if not all(callable(k) for k in kernels):
        raise ValueError("compose: every kernel must be callable")
    n = len(kernels)

    def kernel(key, state, params):
        keys = jax.random.split(key, n)
        if split is not None:
            parts = split(params)
        elif params is None:
            parts = (None,) * n
        else:
            parts = params
        if len(parts) != n:
            raise ValueError(f"compose: params split into {len(parts)} parts for {n} kernels")
        infos = []
        for i, (kern, p) in enumerate(zip(kernels, parts)):
            state, info = kern(keys[i], state, p)
            infos.append(info)
        return state, tuple(infos) if join is None else join(tuple(infos))

    return kernel
