"""The range-only robot sampler: path, beacons, offsets and noise scales jointly, composed from the core's pieces.

The flat state of :mod:`sensorcal_jax.models.robot_range` is laid out for the core as ``(n_sites, 3, chains)``:
one site per keyframe step (its three whitened coordinates), one per beacon ``(x, y, offset)``, two for the
globals ``(log sigma, log s (held), heading bias)`` and ``(range scale, log tau, 0)`` (a padding coordinate that never
moves).  One kernel, ``mcmc.base.compose`` of

1. a ``mcmc.single_site`` sweep over the beacons with the ring-crossing moves of :mod:`.range_moves` (walk,
   flip, rotation, trilateration), the rest held;
2. ``joint_moves`` blackjax HMC moves of everything at once, whitened by the Cholesky factor of the Laplace
   covariance at the mode (``mcmc.reflective_hmc.whitened_hmc``; sigma's and tau's prior walls reflect).

The beacons' walk scales and the HMC step size are tuned by ``mcmc.adaptation`` in ``mcmc.chunked.warm_up``'s
windows; a chain whose log density then lies more than ``stuck_nats`` below the best chain's (a far worse
local mode: its mass is negligible) starts again near the mode (counted: ``acceptance["restarted_chains"]``);
optionally (``metric_rounds``), ``metric_draws`` draws re-estimate the HMC's whitening (their covariance shrunk
to its diagonal) and the step size is tuned again (Stan's windowed metric adaptation, in rounds); draws come
from ``mcmc.chunked.sample_until`` until the split R-hat of every beacon coordinate,
offset and global is below ``rhat_target`` (or ``max_draws``, said in the result).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ...mcmc import adaptation
from ...mcmc.base import State, compose
from ...mcmc.chunked import chains_last, sample_until, stop_rule, warm_up
from ...mcmc.moves import MoveInfo
from ...mcmc.reflective_hmc import whitened_hmc_moves
from ...mcmc.schedule import Tuning
from ...mcmc.single_site import build_sweep
from ...models import robot_range as rr
from .range_moves import MOVES, beacon_proposal

__all__ = ["RangeSamplerSettings", "RangeRun", "run_sampler", "to_position", "to_theta"]

HMC_TARGET = 0.65


@dataclass(frozen=True)
class RangeSamplerSettings:
    """The sampler's schedule (validated; frozen and hashable)."""

    n_chains: int = 4
    tune_windows: int = 8
    tune_window_sweeps: int = 25
    burn_in: int = 100
    thin: int = 1
    chunk_draws: int = 250
    max_draws: int = 2000
    rhat_target: float = 1.05
    start_spread: float = 1.0
    beacon_sweeps: int = 2
    joint_moves: int = 1
    hmc_steps: int = 12
    metric_rounds: int = 0
    metric_draws: int = 150
    stuck_nats: float = 50.0

    def __post_init__(self):
        if not (isinstance(self.stuck_nats, (int, float)) and self.stuck_nats > 0):
            raise ValueError(f"range sampler: stuck_nats must be a number > 0, got {self.stuck_nats!r}")
        for k in ("n_chains", "tune_window_sweeps", "thin", "chunk_draws", "max_draws", "metric_draws"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"range sampler: {k} must be a positive integer, got {v!r}")
        for k in ("tune_windows", "burn_in", "beacon_sweeps", "joint_moves", "hmc_steps", "metric_rounds"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"range sampler: {k} must be a non-negative integer, got {v!r}")
        if self.n_chains < 2:
            raise ValueError(f"range sampler: n_chains must be >= 2 (split R-hat compares chains), got {self.n_chains}")
        if self.chunk_draws < 4 or self.max_draws < self.chunk_draws:
            raise ValueError("range sampler: need chunk_draws >= 4 and max_draws >= chunk_draws")
        if self.beacon_sweeps + self.joint_moves == 0:
            raise ValueError("range sampler: beacon_sweeps and joint_moves cannot both be 0")
        if not (isinstance(self.rhat_target, (int, float)) and self.rhat_target > 1.0):
            raise ValueError(f"range sampler: rhat_target must be a number > 1, got {self.rhat_target!r}")
        if not (isinstance(self.start_spread, (int, float)) and self.start_spread >= 0):
            raise ValueError(f"range sampler: start_spread must be a number >= 0, got {self.start_spread!r}")


class RangeRun(NamedTuple):
    theta: np.ndarray  # (chain, draw, dim) float64
    logdensity: np.ndarray  # (chain, draw)
    acceptance: dict  # per move: mean acceptance over the draws
    scales: np.ndarray
    rhat_trace: list
    converged: bool
    n_sweeps: int


def _perm(data: rr.RangeData) -> np.ndarray:
    """Index of each position coordinate in theta padded by a zero (index dim): position.reshape(-1) ==
    concat(theta, 0)[perm]."""
    T, n, D = data.n_steps, data.n_beacons, data.dim
    w = np.arange(3 * T)
    m = 3 * T + np.arange(2 * n).reshape(n, 2)
    b = 3 * T + 2 * n + np.arange(n)
    beacons = np.concatenate([m, b[:, None]], 1).reshape(-1)
    return np.concatenate([w, beacons, D - 5 + np.arange(5), [D]])


def to_position(theta, data):
    """theta (dim, *c) -> position (n_sites, 3, *c)."""
    p = jnp.asarray(_perm(data))
    ext = jnp.concatenate([theta, jnp.zeros((1,) + theta.shape[1:], theta.dtype)], 0)
    return ext[p].reshape((-1, 3) + theta.shape[1:])


def to_theta(position, data):
    """position (n_sites, 3, *c) -> theta (*c, dim)."""
    inv = jnp.asarray(np.argsort(_perm(data))[: data.dim])
    flat = position.reshape((-1,) + position.shape[2:])[inv]
    return jnp.moveaxis(flat, 0, -1)


def _hmc_kernel(data, variant, prior, geom, n_moves: int, n_steps: int):
    """``n_moves`` whitened HMC moves of the whole state, each chain its own: ``kernel(key, state, step_size)``."""
    S, lo, hi = geom

    def kernel(key, state, step_size):
        C = state.position.shape[-1]
        theta = to_theta(state.position, data)  # (C, dim)

        def one_chain(k, th0):
            logd = lambda d: rr.logdensity(th0 + S @ d, data, variant, prior)
            delta, logd1, acc = whitened_hmc_moves(k, logd, S, th0, lo, hi, step_size, n_steps, n_moves, th0.dtype)
            return th0 + S @ delta, logd1, acc

        new, logd, acc = jax.vmap(one_chain)(jax.random.split(key, C), theta)
        n = jnp.full((C,), n_moves, jnp.int32)
        return State(to_position(new.T, data), logd), MoveInfo(acc[None], n[None], n[None])

    return kernel


@functools.cache
def _kernel(variant: rr.RangeVariant, prior: rr.RangePrior, n_sites: int, sweeps: int, joint_moves: int, steps: int):
    """``kernel(key, state, (scales, (data, geom)))``: one compiled program per variant and shape."""

    def kernel(key, state, params):
        scales, (data, geom) = params
        T, n = data.n_steps, data.n_beacons
        logd = lambda pos: rr.logdensity(to_theta(pos, data), data, variant, prior)
        parts = []
        if sweeps:
            sweep = build_sweep(
                None,
                order="random",
                proposal=beacon_proposal(data, lambda p: to_theta(p, data), T, variant.scale),
                logdensity_fn=logd,
            )
            sites = jnp.tile(T + jnp.arange(n, dtype=jnp.int32), sweeps)
            mask = jnp.ones((n_sites, 3), state.position.dtype)
            if not variant.offsets:  # an inactive offset is held
                mask = mask.at[:, 2].set(0.0)
            parts.append(lambda k, s, sc: sweep(k, s, sc, sites, mask))
        if joint_moves:
            parts.append(_hmc_kernel(data, variant, prior, geom, joint_moves, steps))
        if len(parts) == 1:
            return parts[0](key, state, scales if sweeps else scales[-1])
        return compose(*parts, split=lambda sc: (sc[:n_sites], sc[n_sites]))(key, state, scales)

    return kernel


@functools.cache  # one function per schedule: the compiled warm-up and chunk programs are keyed by it
def _counts(sweeps: int, joint: int, n_sites: int | None = None):
    """(accepted, proposed) of a step's info: the sweep's, then the HMC move's (one entry).  ``n_sites``
    given: the sweep's walk moves (move 0) per site, the shape of the tuned scales; None: per move type
    (walk, flip, rotation, trilateration), pooled over sites and chains, what the draws report."""

    def sweep_rows(x):
        return x[0].reshape(n_sites, -1).sum(-1) if n_sites is not None else x.reshape(len(MOVES), -1).sum(-1)

    def counts(info):
        parts = info if isinstance(info, tuple) else (info,)
        a, p = [], []
        if sweeps:
            a.append(sweep_rows(parts[0].accepted))
            p.append(sweep_rows(parts[0].proposed))
        if joint:
            a.append(parts[-1].accepted.reshape(1, -1).sum(-1))
            p.append(parts[-1].proposed.reshape(1, -1).sum(-1))
        return jnp.concatenate(a).astype(jnp.float32), jnp.concatenate(p).astype(jnp.float32)

    return counts


@functools.cache
def _extract(n_steps: int, n_beacons: int, dim: int):
    """What a draw records, ``(beacon sites, log density, theta)``: one function per shape (as ``_counts``)."""
    sizes = SimpleNamespace(n_steps=n_steps, n_beacons=n_beacons, dim=dim)  # all to_theta reads of the data

    def extract(st):
        return st.position[n_steps:], st.logdensity, to_theta(st.position, sizes)

    return extract


def hmc_geometry(cov: np.ndarray, data, prior, dtype=jnp.float32):
    """(S, lo, hi): the Laplace covariance's Cholesky factor and the state's walls (sigma's and tau's priors)."""
    on = np.any(cov != 0, axis=0)  # the variant's active coordinates; the others never move
    w, V = np.linalg.eigh(0.5 * (cov + cov.T)[np.ix_(on, on)])
    S = np.zeros_like(cov)
    S[np.ix_(on, on)] = np.linalg.cholesky((V * np.maximum(w, 1e-10 * w.max())) @ V.T)
    lo, hi = np.full(data.dim, -1e30), np.full(data.dim, 1e30)
    lo[rr.LOG_SIGMA], hi[rr.LOG_SIGMA] = (math.log(x) for x in prior.sigma)
    lo[rr.LOG_TAU], hi[rr.LOG_TAU] = (math.log(x) for x in prior.tau)
    f = lambda a: jnp.asarray(a, dtype)
    return f(S), f(lo), f(hi)


def empirical_cov(draws, laplace_cov, shrink: float = 0.2) -> np.ndarray:
    """The draws' (draw, chain, dim) covariance over the active coordinates (those of ``laplace_cov``), shrunk
    towards its diagonal by ``shrink`` (fewer draws than coordinates otherwise leave it singular)."""
    on = np.any(laplace_cov != 0, axis=0)
    x = draws.reshape(-1, draws.shape[-1])[:, on]
    c = np.cov(x.T)
    c = (1.0 - shrink) * c + shrink * np.diag(np.diag(c))
    out = np.zeros_like(laplace_cov)
    out[np.ix_(on, on)] = c
    return out


def run_sampler(data, variant, prior, theta, cov, settings: RangeSamplerSettings | None = None, seed: int = 0):
    """Sample the posterior from the mode ``theta`` (dim,) with its Laplace covariance ``cov``."""
    s = settings or RangeSamplerSettings()
    rng = np.random.default_rng(seed)
    C = s.n_chains
    geom = hmc_geometry(np.asarray(cov, float), data, prior)
    S64 = np.asarray(geom[0], float)
    th = np.asarray(theta, float)[:, None] + s.start_spread * S64 @ rng.standard_normal((data.dim, C))
    lo, hi = np.asarray(geom[1], float), np.asarray(geom[2], float)
    th = np.clip(th, lo[:, None] + 1e-6, hi[:, None] - 1e-6)
    pos0 = to_position(jnp.asarray(th, jnp.float32), data)
    state = State(pos0, rr.logdensity(to_theta(pos0, data), data, variant, prior))
    n_sites = pos0.shape[0]
    sweeps, joint = int(s.beacon_sweeps), int(s.joint_moves)
    kernel = _kernel(variant, prior, n_sites, sweeps, joint, int(s.hmc_steps))
    scale_parts, targets = [], []
    if sweeps:
        scale_parts.append(jnp.full((n_sites,), 0.5, jnp.float32))
        targets.append(np.full(n_sites, 0.44))
    if joint:
        scale_parts.append(jnp.full((1,), 1.0 / data.dim**0.25, jnp.float32))
        targets.append(np.full(1, HMC_TARGET))
    scales = jnp.concatenate(scale_parts)
    counts = _counts(sweeps, joint, n_sites)
    tuning = Tuning(
        adaptation.scale_adaptation(target=np.concatenate(targets)), s.tune_windows, s.tune_window_sweeps, counts
    )
    extra = (data, geom)
    k_warm, k_draw = jax.random.split(jax.random.key(seed))
    state, scales, _ = warm_up(kernel, k_warm, state, scales, tuning, s.burn_in, extra)
    T = data.n_steps
    restarted = 0
    for r in range(2):  # a chain stuck in a far worse local mode starts again near the mode
        ld = np.asarray(state.logdensity, float)
        stuck = ld < ld.max() - s.stuck_nats
        if not stuck.any():
            break
        restarted += int(stuck.sum())
        th_new = np.asarray(theta, float)[:, None] + 0.5 * S64 @ rng.standard_normal((data.dim, C))
        th_new = np.clip(th_new, lo[:, None] + 1e-6, hi[:, None] - 1e-6)
        fresh = to_position(jnp.asarray(th_new, jnp.float32), data)
        pos = jnp.where(jnp.asarray(stuck)[None, None, :], fresh, state.position)
        state = State(pos, rr.logdensity(to_theta(pos, data), data, variant, prior))
        burn = Tuning(tuning.adaptation, 0, s.tune_window_sweeps, counts)  # no windows: a burn-in, scales kept
        state, _, _ = warm_up(kernel, jax.random.fold_in(k_warm, 77 + r), state, scales, burn, s.burn_in, extra)

    extract = _extract(T, data.n_beacons, data.dim)
    n_metric = 0
    for r in range(s.metric_rounds if joint else 0):  # the HMC metric from the chains' own draws
        k_r = jax.random.fold_in(k_warm, 1000 + r)
        once = stop_rule("split_rhat", 1e9, lambda d: chains_last(d[0]), s.metric_draws, s.metric_draws)
        res = sample_until(kernel, k_r, state, (scales, extra), once, counts=_counts(sweeps, joint), extract=extract)
        state = res.state
        geom = hmc_geometry(empirical_cov(np.asarray(res.draws[2], float), np.asarray(cov, float)), data, prior)
        extra = (data, geom)
        state, scales, _ = warm_up(kernel, jax.random.fold_in(k_r, 1), state, scales, tuning, 0, extra)
        n_metric += s.metric_draws + s.tune_windows * s.tune_window_sweeps

    rule = stop_rule("split_rhat", s.rhat_target, lambda d: chains_last(d[0]), s.chunk_draws, s.max_draws)
    res = sample_until(
        kernel, k_draw, state, (scales, extra), rule, thin=s.thin, counts=_counts(sweeps, joint), extract=extract
    )
    _, logd, theta_draws = (np.asarray(v, float) for v in res.draws)  # (draw, C), (draw, C, dim)
    acc, prop = (np.asarray(v, float) for v in res.stats)
    names = (list(MOVES) if sweeps else []) + (["hmc"] if joint else [])
    acceptance = {nm: float(acc[i] / max(prop[i], 1.0)) for i, nm in enumerate(names)}
    acceptance["restarted_chains"] = restarted
    n_sweeps = s.tune_windows * s.tune_window_sweeps + s.burn_in + n_metric + theta_draws.shape[0] * s.thin
    return RangeRun(
        np.transpose(theta_draws, (1, 0, 2)),
        logd.T,
        acceptance,
        np.asarray(scales),
        res.values,
        bool(res.converged),
        int(n_sweeps),
    )
