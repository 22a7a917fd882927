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

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .chunked import (
    _DIAGNOSTICS,
    StopRule,
    UntilResult,
    _chunk_fn,
    _max_diagnostic,
    _warm_up_steps,
    chains_last,
    sample_until,
    stop_rule,
    warm_up,
)
from .schedule import (
    DEFAULT_COUNTS,
    BurnInResult,
    DrawResult,
    Plateau,
    Tuning,
    _add,
    _check_count,
    _zero_counts,
    acceptance_counts,
    burn_in_and_draw,
    draw,
    mean_logdensity,
    run_steps,
    tune,
)

__all__ = [
    "Tuning",
    "Plateau",
    "RunResult",
    "DrawResult",
    "BurnInResult",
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
    "map_chains",
    "CHAIN_METHODS",
    "warm_up",
    "_DIAGNOSTICS",
    "_chunk_fn",
    "_max_diagnostic",
    "_warm_up_steps",
]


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


CHAIN_METHODS = ("vmap", "sequential")


def map_chains(fn, *args, chain_method: str = "sequential"):
    """``fn`` applied to each slice of ``args`` along their leading (chain) axis, stacked: ``"vmap"`` runs the
    chains side by side (``jax.vmap``: a step of every chain at once, e.g. NUTS then waits for the longest
    trajectory), ``"sequential"`` one after another (``lax.map``), as numpyro's ``MCMC(chain_method=...)``."""
    if chain_method == "vmap":
        return jax.vmap(fn)(*args)
    if chain_method == "sequential":
        return jax.lax.map(lambda a: fn(*a), args)
    raise ValueError(f"chain_method must be one of {CHAIN_METHODS}, got {chain_method!r}")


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
    counts: Callable = DEFAULT_COUNTS,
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
        state, draws, stats, n_burnin, burn_trace, per = burn_in_and_draw(
            kernel, k_burn, state, params, burn_in, n_draws, thin, counts, extract, trace_fn, zero, draw_counts
        )
    else:
        _check_count("burn_in", burn_in, 0)
        state, stats = run_steps(kernel, k_burn, state, params, burn_in, counts, zero)
        burn_trace = jnp.asarray(trace_fn(state))[None]
        state, draws, c, per = draw(kernel, k_draw, state, params, n_draws, thin, counts, extract, zero, draw_counts)
        stats, n_burnin = _add(stats, c), burn_in
    return RunResult(state, params, draws, stats, tune_trace, burn_trace, n_burnin, per)
