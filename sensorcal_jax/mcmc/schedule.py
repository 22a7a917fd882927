"""The pieces of the runner's schedule (re-exported by :mod:`sensorcal_jax.mcmc.runner`, which documents them):
step counts, tuning windows, draws and the plateau burn-in, each jittable and vmappable, each returning a
fixed-arity NamedTuple (optional parts ``None``)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .adaptation import ScaleAdaptation


def mean_logdensity(state):
    """Mean of ``state.logdensity`` over every chain axis (a scalar)."""
    return jnp.mean(state.logdensity)


@functools.cache
def acceptance_counts(move: int = 0, pool_axes=-1) -> Callable:
    """``info -> (accepted, proposed)`` of move type ``move`` of an info with ``(n_moves, ...)`` fields
    (one function per argument pair, so compiled programs keyed on it are shared across calls).

    pool_axes: the axes of ``info.accepted[move]`` summed (pooled), e.g. -1 for the trailing
    chain axis of ``SweepInfo`` ``(n_moves, n_sites, chains)``; ``None`` keeps every axis.
    """
    if not isinstance(move, (int, np.integer)) or move < 0:
        raise ValueError(f"move must be a non-negative integer, got {move!r}")

    def counts(info):
        a, p = info.accepted[move], info.proposed[move]
        if pool_axes is None:
            return a, p
        return a.sum(pool_axes), p.sum(pool_axes)

    return counts


#: ``acceptance_counts()``: move type 0, pooled over the trailing chain axis (the runners' default counts).
DEFAULT_COUNTS = acceptance_counts()


class Tuning(NamedTuple):
    """Tuning phase: ``n_windows`` windows of ``window_steps`` steps, then ``adaptation.update``.

    counts(info) -> (accepted, proposed), broadcastable to the adapted scale.
    """

    adaptation: ScaleAdaptation
    n_windows: int
    window_steps: int
    counts: Callable = DEFAULT_COUNTS


class Plateau(NamedTuple):
    """Burn-in until ``score(state)`` stops increasing: the first step t >= min_steps with
    score(t) <= score(t - 1) ends it (that step is discarded too); at most ``max_steps``."""

    min_steps: int = 1
    max_steps: int = 200
    score: Callable = mean_logdensity


def _check_count(name, v, minimum):
    if isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{name} must be an integer, got {v!r}")
    if isinstance(v, (int, np.integer)):
        if v < minimum:
            raise ValueError(f"{name} must be >= {minimum}, got {v}")
        return
    if not isinstance(v, jax.Array) or v.ndim != 0 or not jnp.issubdtype(v.dtype, jnp.integer):
        raise ValueError(f"{name} must be an integer (or a traced integer scalar), got {v!r}")


def _zero_counts(kernel, counts, key, state, params):
    """Zeros shaped like ``counts(info)`` (abstract evaluation: nothing runs)."""
    shape = jax.eval_shape(lambda k, s, p: counts(kernel(k, s, p)[1]), key, state, params)
    return jax.tree_util.tree_map(lambda x: jnp.zeros(x.shape, x.dtype), shape)


def _add(a, b):
    return jax.tree_util.tree_map(jnp.add, a, b)


def run_steps(kernel, key, state, params, n_steps, counts, zero=None, split_keys: bool = False):
    """``n_steps`` kernel steps (step ``j`` uses ``fold_in(key, j)``, or ``split(key, n_steps)[j]`` with
    ``split_keys``, which needs a static ``n_steps``); returns (state, summed counts)."""
    _check_count("n_steps", n_steps, 0)
    zero = _zero_counts(kernel, counts, key, state, params) if zero is None else zero
    if split_keys:

        def scan_body(carry, k):
            st, tot = carry
            st, info = kernel(k, st, params)
            return (st, _add(tot, counts(info))), None

        return jax.lax.scan(scan_body, (state, zero), jax.random.split(key, n_steps))[0]

    def body(j, carry):
        st, tot = carry
        st, info = kernel(jax.random.fold_in(key, j), st, params)
        return st, _add(tot, counts(info))

    return jax.lax.fori_loop(0, n_steps, body, (state, zero))


def tune(kernel, key, state, params, tuning: Tuning, trace_fn=mean_logdensity):
    """Tuning windows; returns (state, adaptation state, trace_fn after each window)."""
    _check_count("tuning.n_windows", tuning.n_windows, 0)
    _check_count("tuning.window_steps", tuning.window_steps, 1)
    adapt = tuning.adaptation
    ad0 = adapt.init(params)
    zero = _zero_counts(kernel, tuning.counts, key, state, ad0.scale)

    def window(carry, k):
        st, ad = carry
        st, (acc, prop) = run_steps(kernel, k, st, ad.scale, tuning.window_steps, tuning.counts, zero)
        ad = adapt.update(ad, acc, prop)
        return (st, ad), trace_fn(st)

    (state, ad), trace = jax.lax.scan(window, (state, ad0), jax.random.split(key, tuning.n_windows))
    return state, ad, trace


class DrawResult(NamedTuple):
    """What :func:`draw` returns (always these four; ``draw_stats`` is ``None`` without ``draw_counts``)."""

    state: object  # final state
    draws: object  # extract(state) stacked over draws: (n_draws, ...)
    stats: object  # counts summed over every step
    draw_stats: object = None  # draw_counts summed over each draw's thin steps: (n_draws, ...)


def draw(
    kernel,
    key,
    state,
    params,
    n_draws: int,
    thin,
    counts,
    extract=lambda s: s,
    zero=None,
    draw_counts: Callable | None = None,
    split_keys: bool = False,
) -> DrawResult:
    """``n_draws`` draws, one after every ``thin`` steps (``thin`` may be traced; 0 repeats the state).

    Draw ``d`` runs its steps with key ``split(key, n_draws)[d]`` (:func:`run_steps`, ``split_keys`` as there).
    Returns a :class:`DrawResult`: the state, the draws stacked on a leading axis, the summed counts, and with
    ``draw_counts`` (a second ``info -> counts`` function) its counts over each draw's ``thin`` steps, stacked
    ``(n_draws, ...)`` (e.g. per-chain acceptance of every draw; ``None`` without it)."""
    _check_count("n_draws", n_draws, 0)
    _check_count("thin", thin, 0)
    zero = _zero_counts(kernel, counts, key, state, params) if zero is None else zero
    if draw_counts is not None:
        both = lambda info: (counts(info), draw_counts(info))
        zero = (zero, _zero_counts(kernel, draw_counts, key, state, params))
        state, draws, (c, per) = _draw(kernel, key, state, params, n_draws, thin, both, extract, zero, split_keys)
        return DrawResult(state, draws, jax.tree_util.tree_map(lambda x: x.sum(0), c), per)
    state, draws, c = _draw(kernel, key, state, params, n_draws, thin, counts, extract, zero, split_keys)
    return DrawResult(state, draws, jax.tree_util.tree_map(lambda x: x.sum(0), c))


def _draw(kernel, key, state, params, n_draws, thin, counts, extract, zero, split_keys=False):
    def body(st, k):
        st, c = run_steps(kernel, k, st, params, thin, counts, zero, split_keys)
        return st, (extract(st), c)

    state, (draws, c) = jax.lax.scan(body, state, jax.random.split(key, n_draws))
    return state, draws, c


class BurnInResult(NamedTuple):
    """What :func:`burn_in_and_draw` returns (always these six; ``draw_stats`` is ``None`` without
    ``draw_counts``)."""

    state: object  # final state
    draws: object  # extract(state) stacked over draws: (n_draws, ...)
    stats: object  # counts summed over burn-in and draws
    n_burnin: object  # burn-in steps made
    trace: object  # trace_fn at the start and after each burn-in step: (max_steps + 1, ...), NaN after
    draw_stats: object = None  # draw_counts summed over each draw's thin steps: (n_draws, ...)


class _Loop(NamedTuple):
    key: jax.Array
    state: object
    score: jax.Array
    t: jax.Array  # burn-in steps done
    burning: jax.Array
    j: jax.Array  # sampling steps done
    draws: object
    trace: jax.Array
    tot: object
    per: object  # draw_counts per draw (n_draws, ...), or () without them


def burn_in_and_draw(
    kernel,
    key,
    state,
    params,
    plateau: Plateau,
    n_draws: int,
    thin: int,
    counts,
    extract=lambda s: s,
    trace_fn=mean_logdensity,
    zero=None,
    draw_counts: Callable | None = None,
) -> BurnInResult:
    """Plateau burn-in, then ``n_draws`` draws every ``thin`` steps, in one ``while_loop``.

    Step keys: ``key, sub = split(key)`` per step, ``sub`` to the kernel.  Returns a :class:`BurnInResult`
    (state, draws, summed counts over burn-in and draws, burn-in steps, burn-in trace, and ``draw_stats``:
    the ``draw_counts`` over each draw's ``thin`` steps stacked ``(n_draws, ...)``, ``None`` without them).
    """
    _check_count("plateau.min_steps", plateau.min_steps, 0)
    _check_count("plateau.max_steps", plateau.max_steps, 0)
    _check_count("n_draws", n_draws, 1)
    _check_count("thin", thin, 1)
    if plateau.min_steps > plateau.max_steps:
        raise ValueError(f"plateau.min_steps ({plateau.min_steps}) must be <= max_steps ({plateau.max_steps})")
    max_steps = int(plateau.max_steps)
    zero = _zero_counts(kernel, counts, key, state, params) if zero is None else zero
    tr0 = jnp.asarray(trace_fn(state))
    trace0 = jnp.full((max_steps + 1,) + tr0.shape, jnp.nan, tr0.dtype).at[0].set(tr0)
    one = jax.eval_shape(extract, state)
    draws0 = jax.tree_util.tree_map(lambda x: jnp.zeros((n_draws,) + x.shape, x.dtype), one)
    per0 = (
        ()
        if draw_counts is None
        else jax.tree_util.tree_map(
            lambda x: jnp.zeros((n_draws,) + x.shape, x.dtype), _zero_counts(kernel, draw_counts, key, state, params)
        )
    )

    def body(lp: _Loop):
        key, sub = jax.random.split(lp.key)
        st, info = kernel(sub, lp.state, params)
        score = plateau.score(st)
        t = lp.t + lp.burning.astype(jnp.int32)
        stop = (t >= plateau.min_steps) & ~(score > lp.score)
        still = lp.burning & ~stop & (t < max_steps)
        trace = jnp.where(lp.burning, lp.trace.at[jnp.minimum(t, max_steps)].set(trace_fn(st)), lp.trace)
        # a step of the sampling phase; every thin-th is a draw
        keep = ~lp.burning & ((lp.j + 1) % thin == 0)
        d = jnp.minimum(lp.j // thin, n_draws - 1)
        draws = jax.tree_util.tree_map(lambda buf, x: jnp.where(keep, buf.at[d].set(x), buf), lp.draws, extract(st))
        j = lp.j + (~lp.burning).astype(jnp.int32)
        per = lp.per
        if draw_counts is not None:  # a sampling step counts towards the draw it leads to
            per = jax.tree_util.tree_map(
                lambda buf, x: jnp.where(lp.burning, buf, buf.at[d].add(x)), per, draw_counts(info)
            )
        return _Loop(key, st, score, t, still, j, draws, trace, _add(lp.tot, counts(info)), per)

    lp0 = _Loop(
        key,
        state,
        plateau.score(state),
        jnp.int32(0),
        jnp.bool_(max_steps > 0),
        jnp.int32(0),
        draws0,
        trace0,
        zero,
        per0,
    )
    lp = jax.lax.while_loop(lambda lp: lp.j < n_draws * thin, body, lp0)
    return BurnInResult(lp.state, lp.draws, lp.tot, lp.t, lp.trace, lp.per if draw_counts is not None else None)
