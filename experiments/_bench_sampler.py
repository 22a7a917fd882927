"""The pieces the sampler benchmarks (bench_pslp, bench_robot) build their samplers from: AOT compiling, the
timed interleaved sampling phase of a ``Sampler``, and the draws' ESS / R-hat / RMSE statistics."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


def _compile(fn, *args):
    """AOT-compile ``jax.jit(fn)`` for these arguments; returns (compiled, seconds)."""
    import jax

    t0 = time.perf_counter()
    c = jax.jit(fn).lower(*args).compile()
    return c, time.perf_counter() - t0


def _robust(chunk_times):
    """Load-robust sampling time: median chunk time x number of chunks."""
    t = np.asarray(chunk_times, float)
    return float(np.median(t) * t.size)


def _segments(n, k):
    """Split range(n) into k contiguous, nearly equal segments (some may be empty)."""
    return [list(s) for s in np.array_split(np.arange(n), k)]


def _ess_stats(draws_cdk, seconds):
    """draws (chain, draw, 80) -> min/median ESS, min ESS/s, max split R-hat."""
    from sensorcal_jax.mcmc.diagnostics import ess, split_rhat

    x = np.asarray(draws_cdk, np.float64)
    e = np.asarray(ess(x, "bulk"))
    r = np.asarray(split_rhat(x))
    return {
        "draws_per_chain": int(x.shape[1]),
        "chains": int(x.shape[0]),
        "min_ess": float(e.min()),
        "median_ess": float(np.median(e)),
        "min_ess_per_s": float(e.min() / seconds),
        "max_split_rhat": float(np.nanmax(r)),
        "worst_coord": int(np.argmin(e)),
    }


def _rmse(est_free, truth_free):
    """Per-sensor 2-D RMSE: sqrt(mean_i ||x_i - x_i*||^2) (the CRLB's sqrt(trace / n))."""
    return float(np.sqrt(np.mean(np.sum((np.asarray(est_free) - truth_free) ** 2, axis=-1))))


def _timing(ct) -> dict:
    return {"sample_s": float(np.sum(ct)), "sample_s_robust": _robust(ct)}


def _draw_stats(P, r, cdk, with_rmse=True):
    """ESS / R-hat of (chain, draw, 80) draws over r's sampling time, posterior mean and sd (added to r)."""
    r.update(_ess_stats(cdk, r["sample_s"]))
    r["mean_free"] = cdk.reshape(-1, P.nf, 2).mean(0)
    r["sd_free"] = cdk.reshape(-1, P.dim).std(0)
    if with_rmse:
        r["posterior_mean_rmse"] = _rmse(r["mean_free"], P.truth_free)
    return r


@dataclass
class Sampler:
    """A sampler set up and tuned: ``phase`` runs its sampling phase one segment per ``next``;
    ``finish()`` (after the phase) returns its results; ``rec`` holds what the phase recorded."""

    name: str
    phase: Iterator
    finish: Callable[[], dict]
    rec: dict = field(default_factory=dict)


def _phase(n_chunks, K, state, chunk, rec):
    """Run ``state, out = chunk(w, state)`` for w < n_chunks in K segments (yield after each), each call
    timed to ``block_until_ready``; records chunk_times / outs / final state in ``rec``."""
    import jax

    ct, outs = [], []
    for seg in _segments(n_chunks, K):
        for w in seg:
            t1 = time.perf_counter()
            state, out = jax.block_until_ready(chunk(w, state))
            ct.append(time.perf_counter() - t1)
            outs.append(out)
        yield
    rec.update(chunk_times=ct, outs=outs, final=state)


def nuts_burn_in(kernel, record, z0, key, n_chunks: int, n_chains: int, chunk_steps: int):
    """blackjax NUTS ``kernel`` on ``n_chains`` vmapped chains started at ``z0``: its chunk (``chunk_steps`` steps,
    each recording ``record(states, info)``) AOT-compiled, then ``n_chunks`` burn-in chunks.  Returns (states, the
    compiled ``chunk(key, states)``, its compile seconds, the burn-in seconds)."""
    import jax

    def nuts_chunk(key, states):
        def body(s, k):
            s, info = jax.vmap(kernel.step)(jax.random.split(k, n_chains), s)
            return s, record(s, info)

        return jax.lax.scan(body, states, jax.random.split(key, chunk_steps))

    states = jax.jit(jax.vmap(kernel.init))(z0)
    chunk_c, t_c = _compile(nuts_chunk, key, states)
    t0 = time.perf_counter()
    for k in jax.random.split(key, n_chunks) if n_chunks > 0 else []:
        states, _ = chunk_c(k, states)
    states = jax.block_until_ready(states)
    return states, chunk_c, t_c, time.perf_counter() - t0
