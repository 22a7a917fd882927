"""A preconditioned Gaussian random walk on the whole position at once (a block Metropolis move).

``x' = x + scale * (S @ eps)`` with ``S`` a fixed square root of a proposal covariance (e.g. the
inverse Hessian of the negative log density at its mode, the Laplace approximation) and
``eps ~ N(0, I)``; symmetric, so the Metropolis ratio is the density ratio.  Positions keep the
core's layout ``(n_sites, site_dim, *chains)``; ``S`` acts on the flattened
``n_sites * site_dim`` coordinates.  Single-site sweeps mix slowly along directions where many
sites are strongly correlated (a robot path, where every increment moves every later pose); one
block move along the Laplace covariance moves them together.  Combine it with a sweep in one
kernel (:func:`sweep_then_block`) so the runner tunes both scales.

For a target close to a known Gaussian ``N(c, S S^T)`` in many dimensions (a long robot path
around its Laplace approximation), :func:`block_pcn_step` is the preconditioned Crank-Nicolson
move: in whitened coordinates ``z = S^-1 (x - c)``, ``z' = sqrt(1 - beta^2) z + beta eps``; it is
reversible with respect to the Gaussian, so the Metropolis ratio is the ratio of the target to the
Gaussian, and its acceptance does not fall with the dimension as a random walk's does (``beta = 1``
is the independence sampler from the Gaussian).  The tuned scale is ``beta`` (clipped to (0, 1]).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .base import compose, metropolis, split_last
from .moves import MoveInfo
from .single_site import SingleSiteState

__all__ = [
    "BlockNoise",
    "block_noise",
    "block_rw_step",
    "block_rw_kernel",
    "block_pcn_step",
    "block_pcn_kernel",
    "sweep_then_block",
]


class BlockNoise(NamedTuple):
    eps: jax.Array  # (n_moves, P, *chains) standard normal
    log_u: jax.Array  # (n_moves, *chains) log U(0, 1)


def block_noise(key, n_moves: int, P: int, chain_shape: tuple, dtype=jnp.float32) -> BlockNoise:
    k1, k2 = jax.random.split(key)
    eps = jax.random.normal(k1, (n_moves, P) + tuple(chain_shape), dtype)
    u = jax.random.uniform(k2, (n_moves,) + tuple(chain_shape), dtype, minval=1e-38, maxval=1.0)
    return BlockNoise(eps, jnp.log(u))


def _check_square(name: str, m, shape) -> int:
    P = shape[0] * shape[1]
    if m.shape != (P, P):
        raise ValueError(f"{name} must have shape ({P}, {P}) for positions {shape}, got {m.shape}")
    return P


def _metropolis(st: SingleSiteState, new, new_logd, log_u, log_hastings=None):
    """Accept the whole position ``new`` by :func:`base.metropolis`; an accepted step stores its full density."""
    pos, accept = metropolis(log_u, new_logd - st.logdensity, new, st.position, log_hastings)
    return SingleSiteState(pos, jnp.where(accept, new_logd, st.logdensity)), accept


def _move_info(acc, chains) -> MoveInfo:
    n = jnp.full(chains, acc.shape[0], jnp.int32)
    return MoveInfo(acc.sum(0)[None], n[None], n[None])


def _kernel(step: Callable, P: int, n_moves: int):
    """``kernel(key, state, scale)``: ``step(state, scale, noise)`` with ``n_moves`` moves' noise drawn from key."""

    def kernel(key, state, scale):
        return step(state, scale, block_noise(key, n_moves, P, state.position.shape[2:], state.position.dtype))

    return kernel


def block_rw_step(logdensity_fn: Callable, sqrt_cov, state: SingleSiteState, scale, noise: BlockNoise):
    """``n_moves`` block proposals in turn with the given noise; returns (state, MoveInfo with one move row)."""
    S = jnp.asarray(sqrt_cov)
    shape = state.position.shape
    P = _check_square("sqrt_cov", S, shape)

    def one(st, x):
        eps, log_u = x
        new = st.position + scale * (S @ eps.reshape(P, -1)).reshape(shape)
        st, accept = _metropolis(st, new, logdensity_fn(new), log_u)
        return st, accept.astype(jnp.int32)

    state, acc = jax.lax.scan(one, state, (noise.eps, noise.log_u))
    return state, _move_info(acc, shape[2:])


def block_rw_kernel(logdensity_fn: Callable, sqrt_cov, n_moves: int = 1):
    """``kernel(key, state, scale) -> (state, MoveInfo)``: ``n_moves`` block proposals."""
    return _kernel(
        lambda st, scale, noise: block_rw_step(logdensity_fn, sqrt_cov, st, scale, noise),
        jnp.asarray(sqrt_cov).shape[0],
        n_moves,
    )


def block_pcn_step(logdensity_fn: Callable, center, sqrt_cov, whiten, state: SingleSiteState, beta, noise: BlockNoise):
    """``n_moves`` preconditioned Crank-Nicolson proposals around ``N(center, S S^T)``: ``sqrt_cov`` S (P, P) and
    ``whiten`` its inverse W (e.g. ``S = L^-T``, ``W = L^T`` for the Cholesky factor L of the precision);
    ``center`` of the positions' shape without the chain axes.  With ``z = W (x - c)``, the proposal is
    ``x' = c + rho (x - c) + beta S eps`` (one product with S per move; z is carried), rho = sqrt(1 - beta^2).
    Returns (state, MoveInfo with one move row)."""
    S, W = jnp.asarray(sqrt_cov), jnp.asarray(whiten)
    shape = state.position.shape
    P = _check_square("sqrt_cov", S, shape)
    _check_square("whiten", W, shape)
    chains = shape[2:]
    c = jnp.asarray(center, state.position.dtype).reshape(P, 1)
    beta = jnp.clip(beta, 1e-6, 1.0)
    rho = jnp.sqrt(1.0 - beta * beta)
    z0 = W @ (state.position.reshape(P, -1) - c)  # (P, C) whitened

    def one(carry, x):
        st, z = carry
        eps, log_u = x
        e = eps.reshape(P, -1)
        z_new = rho * z + beta * e
        new = (c + rho * (st.position.reshape(P, -1) - c) + beta * (S @ e)).reshape(shape)
        log_ref = 0.5 * (jnp.sum(z_new * z_new, 0) - jnp.sum(z * z, 0)).reshape(chains)  # log N(x) - log N(x')
        st, accept = _metropolis(st, new, logdensity_fn(new), log_u, log_ref)
        z = jnp.where(accept.reshape(1, -1), z_new, z)
        return (st, z), accept.astype(jnp.int32)

    (state, _), acc = jax.lax.scan(one, (state, z0), (noise.eps, noise.log_u))
    return state, _move_info(acc, chains)


def block_pcn_kernel(logdensity_fn: Callable, center, sqrt_cov, whiten, n_moves: int = 1):
    """``kernel(key, state, beta) -> (state, MoveInfo)``: ``n_moves`` pCN proposals (:func:`block_pcn_step`)."""
    return _kernel(
        lambda st, beta, noise: block_pcn_step(logdensity_fn, center, sqrt_cov, whiten, st, beta, noise),
        jnp.asarray(sqrt_cov).shape[0],
        n_moves,
    )


def sweep_then_block(sweep_kernel: Callable, block_kernel: Callable):
    """One kernel: a single-site sweep, then the block moves.  ``params = scales`` of shape ``(n_sites + 1,)``,
    the last entry the block scale; info is ``(sweep info, block MoveInfo)``, and
    :func:`counts` gives the ``(accepted, proposed)`` pair of the same shape for ``runner.Tuning``."""

    return compose(sweep_kernel, block_kernel, split=split_last)


def counts(info):
    """(accepted, proposed) per site, then one entry per block move, pooled over the trailing chain axes: the info
    of a sweep composed with any number of block kernels (``(sweep info, block MoveInfo, ...)``), the shape of
    their scales."""
    sinfo, *binfos = info
    a = [sinfo.accepted[0].reshape(sinfo.accepted.shape[1], -1).sum(-1)]
    p = [sinfo.proposed[0].reshape(sinfo.proposed.shape[1], -1).sum(-1)]
    for b in binfos:
        a.append(b.accepted.reshape(1, -1).sum(-1))
        p.append(b.proposed.reshape(1, -1).sum(-1))
    return jnp.concatenate(a).astype(jnp.float32), jnp.concatenate(p).astype(jnp.float32)
