"""Host loops over compiled chunks of the runner's pieces (re-exported by :mod:`sensorcal_jax.mcmc.runner`):
:func:`warm_up` (tuning windows and burn-in as one compiled ``n``-step function) and :func:`sample_until`
(draws in chunks until a :class:`StopRule` on PSRF or split R-hat holds)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import diagnostics
from .schedule import DEFAULT_COUNTS, Tuning, _add, _check_count, acceptance_counts, draw, mean_logdensity, run_steps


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
    counts: Callable = DEFAULT_COUNTS,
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
        state, d, c, per_chunk = chunk(jax.random.fold_in(key, len(parts)), state, params, extract_args)
        if draw_counts is not None:
            per.append(jax.tree_util.tree_map(np.asarray, per_chunk))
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
