"""The RSS sampler: positions and channel jointly, a composition of the MCMC core's pieces.

One kernel, ``mcmc.base.compose`` of three core kernels on the packed position of
:mod:`sensorcal_jax.models.rss` (node sites, then channel sites):

1. ``mcmc.single_site`` sweep over the unknown nodes (each node's groups only, O(its links)), the channel
   held;
2. ``mcmc.block`` random-walk moves of the channel alone, along the Laplace covariance of the channel given
   the positions (the channel block of the Laplace precision, inverted: P0 and n are strongly correlated);
3. ``mcmc.block`` random-walk moves of everything free together along the joint Laplace covariance (the
   network's scale moves with n).

Every scale (one per node, one per block) is tuned by ``mcmc.adaptation`` in ``mcmc.chunked.warm_up``'s
windows, then frozen; draws are taken by ``mcmc.chunked.sample_until`` until the split R-hat of every
position and channel coordinate is below ``rhat_target`` (or ``max_draws``, said in the result).  Chains
start over-dispersed around the mode (``start_spread`` times the Laplace sd).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ...mcmc import adaptation
from ...mcmc.base import State, compose
from ...mcmc.block import block_rw_kernel
from ...mcmc.block import counts as block_counts
from ...mcmc.chunked import chains_last, sample_until, stop_rule, warm_up
from ...mcmc.moves import MoveInfo
from ...mcmc.reflective_hmc import whitened_hmc_moves
from ...mcmc.schedule import Tuning
from ...mcmc.single_site import build_sweep
from ...models import rss
from .rss_map import RSSModel, free_to_position

__all__ = ["RSSSamplerSettings", "SamplerRun", "run_sampler"]


@dataclass(frozen=True)
class RSSSamplerSettings:
    """The sampler's schedule (validated); frozen and hashable."""

    n_chains: int = 8
    tune_windows: int = 10
    tune_window_sweeps: int = 20
    burn_in: int = 200
    thin: int = 1
    chunk_draws: int = 250
    max_draws: int = 1500
    rhat_target: float = 1.05
    start_spread: float = 1.0
    channel_moves: int = 2
    joint_moves: int = 1
    hmc_steps: int = 16
    sweeps: int = 1

    def __post_init__(self):
        for k in ("n_chains", "tune_window_sweeps", "thin", "chunk_draws", "max_draws"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"rss sampler: {k} must be a positive integer, got {v!r}")
        for k in ("tune_windows", "burn_in", "channel_moves", "joint_moves", "hmc_steps", "sweeps"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"rss sampler: {k} must be a non-negative integer, got {v!r}")
        if self.n_chains < 2:
            raise ValueError(f"rss sampler: n_chains must be >= 2 (split R-hat compares chains), got {self.n_chains}")
        if self.chunk_draws < 4 or self.max_draws < self.chunk_draws:
            raise ValueError("rss sampler: need chunk_draws >= 4 and max_draws >= chunk_draws")
        if not (isinstance(self.rhat_target, (int, float)) and self.rhat_target > 1.0):
            raise ValueError(f"rss sampler: rhat_target must be a number > 1, got {self.rhat_target!r}")
        if not (isinstance(self.start_spread, (int, float)) and self.start_spread >= 0):
            raise ValueError(f"rss sampler: start_spread must be a number >= 0, got {self.start_spread!r}")


class SamplerRun(NamedTuple):
    positions: np.ndarray  # (chain, draw, N, 2)
    channel_z: np.ndarray  # (chain, draw, K)
    logdensity: np.ndarray  # (chain, draw)
    acceptance: dict  # per block: mean acceptance over the draws
    scales: np.ndarray  # tuned scales (sites, channel block, joint block)
    rhat_trace: list  # max split R-hat after each chunk
    converged: bool
    n_sweeps: int


def _embed(model: RSSModel, cov_free: np.ndarray) -> np.ndarray:
    """A covariance over the free coordinates as a square root over the packed position's coordinates
    (zero rows for anchors and the padding coordinate)."""
    U, K = len(model.unknown), model.layout.size
    S = model.layout.n_nodes + model.layout.n_sites
    idx = np.concatenate(
        [(2 * model.unknown[:, None] + np.arange(2)).reshape(-1), 2 * model.layout.n_nodes + np.arange(K)]
    )
    assert len(idx) == 2 * U + K
    w, V = np.linalg.eigh(0.5 * (cov_free + cov_free.T))
    root = V * np.sqrt(np.maximum(w, 0.0))
    out = np.zeros((2 * S, 2 * S))
    out[np.ix_(idx, idx)] = root
    return out


def _channel_sqrt(model: RSSModel, cov: np.ndarray) -> np.ndarray:
    """The channel's covariance given the positions: the inverse of the precision's channel block."""
    U2 = 2 * len(model.unknown)
    prec = np.linalg.inv(cov)
    cond = np.linalg.inv(prec[U2:, U2:])
    full = np.zeros_like(cov)
    full[U2:, U2:] = cond
    return _embed(model, full)


HMC_TARGET = 0.65


def _hmc_kernel(data, layout, prior, hmc_geom, n_moves: int, n_steps: int):
    """``n_moves`` blackjax HMC moves of everything free (the unknown nodes and the channel) at once, each chain
    its own: ``kernel(key, state, step_size)``.  In the whitened displacement delta of ``theta = theta_now + S
    delta`` (S the Cholesky factor of the Laplace covariance), identity mass there, the trajectories reflected at
    the prior box's walls (``laplace.reflective_verlet``: a node near the edge of its box moves with the rest
    instead of ending every trajectory outside it), accepted by blackjax's HMC test."""
    S, lo, hi = hmc_geom
    F = S.shape[0]
    U2 = F - layout.size
    unknown = jnp.nonzero(~data.fixed, size=U2 // 2)[0]

    def to_pos(template, theta):
        x = template[: layout.n_nodes].at[unknown].set(theta[:U2].reshape(-1, 2))
        return rss.pack(x, theta[U2:])

    def kernel(key, state, step_size):
        C = state.position.shape[-1]
        pos = jnp.moveaxis(state.position, -1, 0)  # (C, S, 2)

        def one_chain(k, p):
            x, z = rss.unpack(p, layout)
            theta0 = jnp.concatenate([x[unknown].reshape(-1), z])
            logd = lambda d: rss.logdensity(to_pos(p, theta0 + S @ d)[..., None], data, layout, prior)[0]
            delta, logd1, acc = whitened_hmc_moves(k, logd, S, theta0, lo, hi, step_size, n_steps, n_moves, p.dtype)
            return to_pos(p, theta0 + S @ delta), logd1, acc

        new, logd, acc = jax.vmap(one_chain)(jax.random.split(key, C), pos)
        n = jnp.full((C,), n_moves, jnp.int32)
        return State(jnp.moveaxis(new, 0, -1), logd), MoveInfo(acc[None], n[None], n[None])

    return kernel


def _hmc_geometry(model: RSSModel, cov: np.ndarray):
    """(S, lo, hi) float32: the Laplace covariance's Cholesky factor and the free coordinates' walls (the unknown
    nodes' box, P0's prior box; the other channel coordinates are unbounded)."""
    k = cov.shape[0]
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    S = np.linalg.cholesky((V * np.maximum(w, 1e-10 * w.max())) @ V.T)
    U = len(model.unknown)
    lo, hi = np.full(k, -1e30), np.full(k, 1e30)
    lo[: 2 * U] = np.asarray(model.data.lower)[model.unknown].reshape(-1)
    hi[: 2 * U] = np.asarray(model.data.upper)[model.unknown].reshape(-1)
    lo[2 * U], hi[2 * U] = model.prior.p0
    f = lambda a: jnp.asarray(a, jnp.float32)
    return f(S), f(lo), f(hi)


@functools.cache
def _kernel(
    layout: rss.ChannelLayout,
    prior: rss.RSSPrior,
    n_sites: int,
    channel_moves: int,
    joint_moves: int,
    hmc_steps: int,
    sweeps: int,
):
    """``kernel(key, state, (scales, (data, sites, L_channel, L_joint)))``: one compiled program per layout."""

    def kernel(key, state, params):
        scales, (data, sites, l_ch, hmc_geom) = params
        logd = lambda pos: rss.logdensity(pos, data, layout, prior)
        sweep = build_sweep(rss.make_local_delta(data, layout, prior), order="random")
        parts = [lambda k, s, sc: sweep(k, s, sc, jnp.tile(sites, sweeps))]
        if channel_moves:
            parts.append(block_rw_kernel(logd, l_ch, channel_moves))
        if joint_moves:
            parts.append(_hmc_kernel(data, layout, prior, hmc_geom, joint_moves, hmc_steps))
        split = lambda sc: (sc[:n_sites],) + tuple(sc[n_sites + i] for i in range(len(parts) - 1))
        return compose(*parts, split=split)(key, state, scales)

    return kernel


def _extract(state):
    return state.position, state.logdensity


def _starts(model: RSSModel, theta, cov, s: RSSSamplerSettings, rng) -> jnp.ndarray:
    """Chains' starts: the mode plus start_spread x the Laplace draws, the positions clipped into the box."""
    C = s.n_chains
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    eps = rng.standard_normal((len(theta), C))
    th = theta[:, None] + s.start_spread * (V * np.sqrt(np.maximum(w, 0.0))) @ eps
    U = len(model.unknown)
    lo = np.asarray(model.data.lower)[model.unknown].reshape(-1)
    hi = np.asarray(model.data.upper)[model.unknown].reshape(-1)
    th[: 2 * U] = np.clip(th[: 2 * U], lo[:, None], hi[:, None])
    lo_p0, hi_p0 = model.prior.p0
    th[2 * U] = np.clip(th[2 * U], lo_p0, hi_p0)
    return free_to_position(model, jnp.asarray(th, jnp.float32))


def run_sampler(model: RSSModel, theta, cov, settings: RSSSamplerSettings | None = None, seed: int = 0) -> SamplerRun:
    """Sample the posterior of ``model`` from the mode ``theta`` with its Laplace covariance ``cov``."""
    s = settings or RSSSamplerSettings()
    rng = np.random.default_rng(seed)
    layout, prior = model.layout, model.prior
    n_sites = layout.n_nodes + layout.n_sites
    pos0 = _starts(model, np.asarray(theta, float), np.asarray(cov, float), s, rng)
    data = model.data
    state = State(pos0, rss.logdensity(pos0, data, layout, prior))
    l_ch = jnp.asarray(_channel_sqrt(model, cov), jnp.float32)
    extra = (data, jnp.asarray(model.unknown, jnp.int32), l_ch, _hmc_geometry(model, np.asarray(cov, float)))
    kernel = _kernel(layout, prior, n_sites, int(s.channel_moves), int(s.joint_moves), int(s.hmc_steps), int(s.sweeps))
    n_blocks = int(s.channel_moves > 0) + int(s.joint_moves > 0)
    dim = 2 * len(model.unknown) + layout.size
    scales = jnp.concatenate([jnp.full((n_sites,), 0.5, jnp.float32), jnp.full((n_blocks,), 1.0, jnp.float32)])
    if s.joint_moves:  # HMC's step size, with the Laplace covariance as the inverse mass matrix
        scales = scales.at[-1].set(1.0 / dim**0.25)
    target = np.concatenate([np.full(n_sites, 0.44), np.full(n_blocks, 0.25)])
    if s.joint_moves:
        target[-1] = HMC_TARGET
    tuning = Tuning(adaptation.scale_adaptation(target=target), s.tune_windows, s.tune_window_sweeps, block_counts)
    key = jax.random.key(seed)
    k_warm, k_draw = jax.random.split(key)
    state, scales, _ = warm_up(kernel, k_warm, state, scales, tuning, s.burn_in, extra)

    select = lambda d: chains_last(d[0])  # (chain, draw, coordinates): anchors and padding never vary
    rule = stop_rule("split_rhat", s.rhat_target, select, s.chunk_draws, s.max_draws)
    res = sample_until(kernel, k_draw, state, (scales, extra), rule, thin=s.thin, counts=block_counts, extract=_extract)
    packed, logd = (np.asarray(v, float) for v in res.draws)  # (draw, S, 2, C), (draw, C)
    N, K = layout.n_nodes, layout.size
    x = np.transpose(packed[:, :N], (3, 0, 1, 2))  # (C, D, N, 2); the anchors sit at their positions
    z = np.transpose(packed[:, N:].reshape(packed.shape[0], -1, packed.shape[-1])[:, :K], (2, 0, 1))  # (C, D, K)
    acc, prop = (np.asarray(v, float) for v in res.stats)
    rate = acc / np.maximum(prop, 1.0)
    acceptance = {"nodes": float(acc[model.unknown].sum() / max(prop[model.unknown].sum(), 1.0))}
    names = (["channel"] if s.channel_moves else []) + (["joint"] if s.joint_moves else [])
    for i, nm in enumerate(names):
        acceptance[nm] = float(rate[n_sites + i])
    n_sweeps = s.tune_windows * s.tune_window_sweeps + s.burn_in + x.shape[1] * s.thin
    return SamplerRun(x, z, logd.T, acceptance, np.asarray(scales), res.values, bool(res.converged), int(n_sweeps))
