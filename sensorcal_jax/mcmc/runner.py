"""One runner for the schedule every sampler repeats: tuning windows, burn-in, draws, a stop rule.

A sampler supplies a kernel ``kernel(key, state, params) -> (state, info)``
(``params`` is what the tuning adapts, e.g. the proposal scales; ``None`` for a
kernel with nothing to tune) and small functions of its own:

* ``counts(info)``: the pytree of counts a run sums over its steps (the sampling
  phase's statistics; for tuning, an ``(accepted, proposed)`` pair, e.g.
  :func:`acceptance_counts`);
* ``extract(state)``: what a draw records (default: the state);
* ``trace_fn(state)``: what the log-density trace records (default: mean log density
  over the chains).

The pieces (each jittable and vmappable; step counts may be traced integers):

* :func:`run_steps`: ``n`` steps, step ``j`` with key ``fold_in(key, j)``;
* :func:`tune`: windows of :func:`run_steps`, ``scale_adaptation`` after each;
* :func:`draw`: ``n_draws`` draws, every ``thin`` steps;
* :func:`burn_in_and_draw`: the thesis' Ch.3 §2.1 burn-in (steps are discarded until
  the mean log density stops increasing, min/max bounded), then the draws, in one
  ``while_loop`` (the kernel is traced once); step keys chain ``key, sub = split(key)``;
* :func:`run`: tuning, then a fixed or :class:`Plateau` burn-in, then draws, with the
  key split in three (tuning, burn-in, draws);
* :func:`vmap_kernel`: independent restarts (a leading axis of the state) as one kernel;
* :func:`sample_until`: a host loop over jitted chunks of draws until max PSRF or
  split R-hat over the chosen coordinates falls below a threshold (:class:`StopRule`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import diagnostics
from .adaptation import ScaleAdaptation

__all__ = [
    "Tuning",
    "Plateau",
    "RunResult",
    "StopRule",
    "UntilResult",
    "acceptance_counts",
    "mean_logdensity",
    "run_steps",
    "tune",
    "draw",
    "burn_in_and_draw",
    "run",
    "stop_rule",
    "sample_until",
    "chains_last",
    "vmap_kernel",
    "warm_up",
]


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


class Tuning(NamedTuple):
    """Tuning phase: ``n_windows`` windows of ``window_steps`` steps, then ``adaptation.update``.

    counts(info) -> (accepted, proposed), broadcastable to the adapted scale.
    """

    adaptation: ScaleAdaptation
    n_windows: int
    window_steps: int
    counts: Callable = acceptance_counts()


class Plateau(NamedTuple):
    """Burn-in until ``score(state)`` stops increasing: the first step t >= min_steps with
    score(t) <= score(t - 1) ends it (that step is discarded too); at most ``max_steps``."""

    min_steps: int = 1
    max_steps: int = 200
    score: Callable = mean_logdensity


class RunResult(NamedTuple):
    state: object  # final state
    params: object  # the (tuned) kernel parameters
    draws: object  # extract(state) stacked over draws: (n_draws, ...)
    stats: object  # counts summed over burn-in and draws
    tune_trace: object  # trace_fn after each tuning window: (n_windows, ...)
    burnin_trace: (
        object  # fixed burn-in: (1, ...) after it; Plateau: (max_steps + 1, ...), start + each step, NaN after
    )
    n_burnin: object  # burn-in steps made
    draw_stats: object = None  # draw_counts (when given) summed over each draw's thin steps: (n_draws, ...)


def vmap_kernel(kernel, params_axis=None):
    """Kernel over a leading restart axis of the state: restart ``r`` steps with ``split(key, R)[r]``.

    params_axis: ``None`` (one ``params`` shared by every restart) or 0 (per restart)."""

    def step(key, state, params):
        n = jax.tree_util.tree_leaves(state)[0].shape[0]
        return jax.vmap(kernel, in_axes=(0, 0, params_axis))(jax.random.split(key, n), state, params)

    return step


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


def run_steps(kernel, key, state, params, n_steps, counts, zero=None):
    """``n_steps`` kernel steps (step ``j`` uses ``fold_in(key, j)``); returns (state, summed counts)."""
    _check_count("n_steps", n_steps, 0)
    zero = _zero_counts(kernel, counts, key, state, params) if zero is None else zero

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
):
    """``n_draws`` draws, one after every ``thin`` steps (``thin`` may be traced; 0 repeats the state).

    Returns (state, draws stacked on a leading axis, summed counts); with ``draw_counts`` (a second
    ``info -> counts`` function) a fourth value: its counts over each draw's ``thin`` steps, stacked
    ``(n_draws, ...)`` (e.g. per-chain acceptance of every draw)."""
    _check_count("n_draws", n_draws, 0)
    _check_count("thin", thin, 0)
    if draw_counts is not None:
        both = lambda info: (counts(info), draw_counts(info))
        zero = (
            _zero_counts(kernel, counts, key, state, params) if zero is None else zero,
            _zero_counts(kernel, draw_counts, key, state, params),
        )
        state, draws, (c, per) = _draw(kernel, key, state, params, n_draws, thin, both, extract, zero)
        return state, draws, jax.tree_util.tree_map(lambda x: x.sum(0), c), per
    zero = _zero_counts(kernel, counts, key, state, params) if zero is None else zero
    state, draws, c = _draw(kernel, key, state, params, n_draws, thin, counts, extract, zero)
    return state, draws, jax.tree_util.tree_map(lambda x: x.sum(0), c)


def _draw(kernel, key, state, params, n_draws, thin, counts, extract, zero):
    def body(st, k):
        st, c = run_steps(kernel, k, st, params, thin, counts, zero)
        return st, (extract(st), c)

    state, (draws, c) = jax.lax.scan(body, state, jax.random.split(key, n_draws))
    return state, draws, c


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
):
    """Plateau burn-in, then ``n_draws`` draws every ``thin`` steps, in one ``while_loop``.

    Step keys: ``key, sub = split(key)`` per step, ``sub`` to the kernel.  Returns
    (state, draws, summed counts over burn-in and draws, burn-in steps, burn-in trace); with
    ``draw_counts`` a sixth value, its counts over each draw's ``thin`` steps stacked ``(n_draws, ...)``.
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
    if draw_counts is not None:
        return lp.state, lp.draws, lp.tot, lp.t, lp.trace, lp.per
    return lp.state, lp.draws, lp.tot, lp.t, lp.trace


def run(
    kernel,
    key,
    state,
    params=None,
    *,
    n_draws: int,
    thin=1,
    burn_in=0,
    tuning: Tuning | None = None,
    counts: Callable = acceptance_counts(),
    extract=lambda s: s,
    trace_fn=mean_logdensity,
    draw_counts: Callable | None = None,
) -> RunResult:
    """Tuning (optional), burn-in (``int`` steps, may be traced, or a :class:`Plateau`), then draws.

    The key is split in three: tuning, burn-in, draws (a Plateau burn-in and its draws share
    one loop and the burn-in key).  Jittable and vmappable.  ``draw_counts`` (an ``info -> counts``
    function, e.g. ``acceptance_counts(pool_axes=0)`` for per-chain counts pooled over sites) is recorded
    per draw, over the ``thin`` steps that lead to it: ``RunResult.draw_stats`` ``(n_draws, ...)``.
    """
    if tuning is not None and not isinstance(tuning, Tuning):
        raise ValueError(f"tuning must be a Tuning or None, got {type(tuning).__name__}")
    k_tune, k_burn, k_draw = jax.random.split(key, 3)
    if tuning is not None:
        state, ad, tune_trace = tune(kernel, k_tune, state, params, tuning, trace_fn)
        params = ad.scale
    else:
        tr = jnp.asarray(trace_fn(state))
        tune_trace = jnp.zeros((0,) + tr.shape, tr.dtype)
    zero = _zero_counts(kernel, counts, key, state, params)
    if isinstance(burn_in, Plateau):
        out = burn_in_and_draw(
            kernel, k_burn, state, params, burn_in, n_draws, thin, counts, extract, trace_fn, zero, draw_counts
        )
        state, draws, stats, n_burnin, burn_trace = out[:5]
        per = out[5] if draw_counts is not None else None
    else:
        _check_count("burn_in", burn_in, 0)
        state, stats = run_steps(kernel, k_burn, state, params, burn_in, counts, zero)
        burn_trace = jnp.asarray(trace_fn(state))[None]
        out = draw(kernel, k_draw, state, params, n_draws, thin, counts, extract, zero, draw_counts)
        state, draws, c = out[:3]
        per = out[3] if draw_counts is not None else None
        stats, n_burnin = _add(stats, c), burn_in
    return RunResult(state, params, draws, stats, tune_trace, burn_trace, n_burnin, per)


@functools.lru_cache(maxsize=32)
def _warm_up_steps(kernel, counts):
    """The compiled ``n``-step function of :func:`warm_up`, one per (kernel, counts): a second call with the same
    kernel object reuses the program instead of tracing a fresh closure."""
    return jax.jit(lambda k, st, sc, ex, n: run_steps(kernel, k, st, (sc, ex), n, counts))


@functools.lru_cache(maxsize=32)
def _chunk_fn(kernel, extract, counts, chunk_draws: int, thin: int, with_args: bool, draw_counts=None):
    """The compiled chunk of :func:`sample_until`, one per kernel / extract / counts / sizes (as above)."""

    def one_chunk(k, s, p, ea):
        ex = (lambda st: extract(st, ea)) if with_args else extract
        return draw(kernel, k, s, p, chunk_draws, thin, counts, ex, draw_counts=draw_counts)

    return jax.jit(one_chunk)


def warm_up(kernel, key, state, scales, tuning: Tuning | None, burn_in: int, extra=None):
    """Tuning windows, then ``burn_in`` steps, as a host loop over *one* compiled function of ``n`` steps.

    For kernels whose compilation dominates a run (``run`` traces the kernel once for the tuning and once per
    phase).  ``kernel(key, state, (scales, extra))``: ``extra`` rides along untouched (e.g. the model's arrays,
    passed as an argument so the program is compiled per shape, not per data set).  Window ``w`` uses key
    ``fold_in(k_tune, w)``, the burn-in ``k_burn`` (``k_tune, k_burn = split(key)``).
    Returns (state, tuned scales, trace_fn (mean log density) after each window)."""
    _check_count("burn_in", burn_in, 0)
    counts = tuning.counts if tuning is not None else acceptance_counts()
    steps = _warm_up_steps(kernel, counts)
    k_tune, k_burn = jax.random.split(key)
    trace = []
    if tuning is not None:
        _check_count("tuning.n_windows", tuning.n_windows, 0)
        _check_count("tuning.window_steps", tuning.window_steps, 1)
        ad = tuning.adaptation.init(scales)
        for w in range(tuning.n_windows):
            state, (acc, prop) = steps(
                jax.random.fold_in(k_tune, w), state, ad.scale, extra, jnp.int32(tuning.window_steps)
            )
            ad = tuning.adaptation.update(ad, acc, prop)
            trace.append(float(mean_logdensity(state)))
        scales = ad.scale
    if burn_in:
        state, _ = steps(k_burn, state, scales, extra, jnp.int32(burn_in))
    return state, scales, np.asarray(trace)


# ---------------------------------------------------------------------------
# Stop rule (host loop over jitted chunks of draws)
# ---------------------------------------------------------------------------


def chains_last(draws) -> np.ndarray:
    """(draw, ..., chain) draws -> (chain, draw, event) for the diagnostics (chains in the trailing axis)."""
    x = np.asarray(draws)
    if x.ndim < 2:
        raise ValueError(f"draws must have a draw axis and a trailing chain axis, got shape {x.shape}")
    x = np.moveaxis(x, -1, 0)  # (chain, draw, ...)
    return x.reshape(x.shape[0], x.shape[1], -1)


_DIAGNOSTICS = {"psrf": (diagnostics.psrf, 1.2), "split_rhat": (diagnostics.split_rhat, 1.01)}


class StopRule(NamedTuple):
    """Stop when ``max(diagnostic(select(draws))) < threshold`` (see :func:`stop_rule`)."""

    diagnostic: str
    threshold: float
    select: Callable
    chunk_draws: int
    max_draws: int


def stop_rule(
    diagnostic: str = "psrf",
    threshold: float | None = None,
    select: Callable = chains_last,
    chunk_draws: int = 100,
    max_draws: int = 10_000,
) -> StopRule:
    """Ch.7 §3.4: max classic PSRF (default threshold 1.2) or rank-normalised split R-hat (1.01).

    select(draws) -> (chain, draw, *event) array of the coordinates checked, from the draws
    stacked so far (the extract output with a leading draw axis).  Draws are taken
    ``chunk_draws`` at a time up to ``max_draws``.
    """
    if diagnostic not in _DIAGNOSTICS:
        raise ValueError(f"diagnostic must be one of {tuple(_DIAGNOSTICS)}, got {diagnostic!r}")
    threshold = _DIAGNOSTICS[diagnostic][1] if threshold is None else threshold
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float)) or not threshold > 1.0:
        raise ValueError(f"threshold must be a number > 1, got {threshold!r}")
    if not callable(select):
        raise ValueError("select must be callable")
    _check_count("chunk_draws", chunk_draws, 4)
    _check_count("max_draws", max_draws, chunk_draws)
    return StopRule(diagnostic, float(threshold), select, int(chunk_draws), int(max_draws))


def _max_diagnostic(fn, x) -> float:
    """max of the diagnostic over the coordinates of ``x`` (chain, draw, *event), leaving out a coordinate that
    takes one value in every draw of every chain (a quantity the data fix exactly, e.g. a sensor seen only from
    the fixed start pose: its PSRF is 0 / 0, and there is nothing to converge); 1.0 when every one is such."""
    x = np.asarray(x)
    flat = x.reshape(x.shape[:2] + (-1,))
    varies = ~(np.ptp(flat, axis=(0, 1)) == 0)  # a non-finite draw counts as varying (the diagnostic refuses it)
    if not varies.any():
        return 1.0
    v = np.asarray(fn(x)).reshape(-1)
    return float(np.max(v[varies]))


class UntilResult(NamedTuple):
    state: object
    draws: object  # every draw taken, stacked on the leading axis
    stats: object  # counts summed over every step
    values: list  # the max diagnostic after each chunk
    converged: bool
    draw_stats: object = None  # draw_counts (when given) per draw, stacked like draws


def sample_until(
    kernel,
    key,
    state,
    params,
    rule: StopRule,
    *,
    thin: int = 1,
    counts: Callable = acceptance_counts(),
    extract=lambda s: s,
    callback: Callable | None = None,
    extract_args=None,
    draw_counts: Callable | None = None,
) -> UntilResult:
    """Draw in chunks (chunk ``i`` with key ``fold_in(key, i)``, one compiled chunk function) until the rule
    holds or ``rule.max_draws`` draws are taken.  ``callback(n_draws_so_far, value)`` after each chunk
    (a progress bar).  ``params`` (and ``extract_args``, when given: ``extract(state, extract_args)``) are
    arguments of the compiled chunk, not constants in it.  ``draw_counts`` as in :func:`run`: recorded per
    draw (``UntilResult.draw_stats``, stacked like the draws)."""
    if not isinstance(rule, StopRule):
        raise ValueError(f"rule must be a StopRule (see stop_rule), got {type(rule).__name__}")
    _check_count("thin", thin, 1)
    fn = _DIAGNOSTICS[rule.diagnostic][0]

    chunk = _chunk_fn(kernel, extract, counts, rule.chunk_draws, thin, extract_args is not None, draw_counts)
    parts, per, stats, values = [], [], None, []
    converged = False
    while len(parts) * rule.chunk_draws < rule.max_draws:
        out = chunk(jax.random.fold_in(key, len(parts)), state, params, extract_args)
        state, d, c = out[:3]
        if draw_counts is not None:
            per.append(jax.tree_util.tree_map(np.asarray, out[3]))
        parts.append(jax.tree_util.tree_map(np.asarray, d))
        stats = c if stats is None else _add(stats, c)
        drawn = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *parts)
        values.append(_max_diagnostic(fn, rule.select(drawn)))
        if callback is not None:
            callback(len(parts) * rule.chunk_draws, values[-1])
        if values[-1] < rule.threshold:  # nan keeps drawing
            converged = True
            break
    per = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *per) if per else None
    return UntilResult(state, drawn, stats, values, converged, per)
