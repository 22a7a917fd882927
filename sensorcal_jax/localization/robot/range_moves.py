"""Beacon moves that cross a range-only ring's modes (the Ch.6 proposals, given the robot's path).

A beacon site of the range-only sampler is ``(x, y, offset)``; given the current path its sightings were made
from the positions ``q_i`` (:func:`sighting_frame`).  One single-site proposal, the move type drawn from a
uniform shared by the chains at a step (``mcmc.single_site.SiteProposal`` with ``n_shared_aux = 1``):

0. random walk on (x, y, offset) with the site's tuned scale;
1. **flip**: (x, y) reflected across the principal axis of the sighting positions (through their centroid):
   the mirror image a nearly straight stretch of path cannot tell apart.  An involution that keeps area:
   symmetric;
2. **rotation** of (x, y) about the centroid by an angle uniform on (-pi, pi): symmetric;
3. **trilateration**: an independence proposal from the Gauss-Newton fix of the beacon given the path, its
   offset, the range scale and the noise scale, ``N(m*, 4 sigma^2 (J^T J + eps I)^-1)`` (``m*`` from the
   linear least squares of ``r^2 = |m|^2 - 2 m.q + |q|^2`` and one Gauss-Newton step), with its Hastings term.

Every move's ingredients depend on the path, the offset, the range scale and sigma only, never on the beacon's
(x, y), so each is a valid Metropolis-Hastings move of the beacon given the rest.
"""

from __future__ import annotations

import jax.numpy as jnp

from ...mcmc.single_site import SiteProposal, random_walk_move
from ...models import robot_range as rr

__all__ = ["MOVES", "MOVE_PROBS", "beacon_proposal", "sighting_frame"]

MOVES = ("walk", "flip", "rotation", "trilateration")
MOVE_PROBS = (0.55, 0.15, 0.15, 0.15)


def sighting_frame(q, mask):
    """Weighted centroid (2, *c), principal axis (2, *c) and count of the sighting positions q (K, 2, *c) where
    mask (K,) is 1."""
    w = mask.reshape(mask.shape + (1,) * (q.ndim - 2))
    n = jnp.maximum(jnp.sum(w, 0), 1.0)
    c = jnp.sum(w[:, None] * q, 0) / n
    d = (q - c[None]) * w[:, None]
    sxx, syy, sxy = jnp.sum(d[:, 0] ** 2, 0), jnp.sum(d[:, 1] ** 2, 0), jnp.sum(d[:, 0] * d[:, 1], 0)
    ang = 0.5 * jnp.arctan2(2.0 * sxy, sxx - syy)  # direction of the largest spread
    return c, jnp.stack([jnp.cos(ang), jnp.sin(ang)]), n


def _trilaterate(q, r_adj, mask, sigma):
    """Gauss-Newton fix of one beacon: mean (2, *c), Cholesky factor (2, 2, *c) of the proposal covariance."""
    w = mask.reshape(mask.shape + (1,) * (q.ndim - 2))
    # linear least squares in (mx, my, |m|^2): 2 q.m - c = |q|^2 - r^2
    A = jnp.stack([2.0 * q[:, 0], 2.0 * q[:, 1], -jnp.ones_like(q[:, 0])], 1) * w[:, None]
    y = (jnp.sum(q * q, 1) - jnp.maximum(r_adj, 0.0) ** 2) * w
    AtA = jnp.einsum("ki...,kj...->ij...", A, A) + 1e-6 * jnp.eye(3).reshape((3, 3) + (1,) * (q.ndim - 2))
    Aty = jnp.einsum("ki...,k...->i...", A, y)
    sol = jnp.linalg.solve(jnp.moveaxis(AtA, (0, 1), (-2, -1)), jnp.moveaxis(Aty, 0, -1)[..., None])[..., 0]
    m0 = jnp.moveaxis(sol, -1, 0)[:2]
    # one Gauss-Newton step on sum (|m - q| - r)^2, and its curvature
    dv = m0[None] - q
    dist = jnp.sqrt(jnp.sum(dv * dv, 1) + 1e-9)
    J = dv / dist[:, None] * w[:, None]
    res = (r_adj - dist) * w
    JtJ = jnp.einsum("ki...,kj...->ij...", J, J)
    scale2 = jnp.maximum(jnp.trace(JtJ), 1e-6)
    JtJ = JtJ + 1e-3 * scale2 * jnp.eye(2).reshape((2, 2) + (1,) * (q.ndim - 2))
    a, b, d = JtJ[0, 0], JtJ[0, 1], JtJ[1, 1]
    det = a * d - b * b
    inv = jnp.stack([jnp.stack([d, -b]), jnp.stack([-b, a])]) / det
    g = jnp.einsum("ki...,k...->i...", J, res)
    mean = m0 + jnp.einsum("ij...,j...->i...", inv, g)
    cov = 4.0 * sigma**2 * inv
    l11 = jnp.sqrt(cov[0, 0])
    l21 = cov[1, 0] / l11
    l22 = jnp.sqrt(jnp.maximum(cov[1, 1] - l21 * l21, 1e-12))
    return mean, (l11, l21, l22)


def _logq(x, mean, chol):
    l11, l21, l22 = chol
    r0 = (x[0] - mean[0]) / l11
    r1 = (x[1] - mean[1] - l21 * r0) / l22
    return -0.5 * (r0 * r0 + r1 * r1) - jnp.log(l11 * l22)


def beacon_proposal(data: rr.RangeData, to_theta, n_steps: int, variant_scale: bool = True) -> SiteProposal:
    """The beacon sites' proposal (see the module docstring); ``to_theta(position) -> (*c, dim)``; beacon ``j`` is
    site ``n_steps + j``."""
    cum = jnp.cumsum(jnp.asarray(MOVE_PROBS))

    def fn(position, site, current, noise, aux, scale, coord_mask):
        theta = to_theta(position)  # (*c, dim)
        p = rr.unpack(theta, data)
        q = rr.sighting_positions(rr.keyframe_poses(p.w, p.bias, data), p.bias, data)  # (*c, K, 2)
        q = jnp.moveaxis(q, (-2, -1), (0, 1))  # (K, 2, *c)
        j = site - n_steps
        mask = (data.beacon == j).astype(q.dtype)
        centre, axis, _ = sighting_frame(q, mask)
        xy, off = current[:2], current[2]
        edges = cum[:-1].reshape((-1,) + (1,) * aux[0].ndim)
        move = jnp.sum(aux[0][None] > edges, 0).astype(jnp.int32)  # a shared row: one move type per step
        walk = random_walk_move(current, noise, scale, coord_mask)
        v = xy - centre
        flip = centre + 2.0 * jnp.sum(v * axis, 0) * axis - v
        phi = jnp.pi * (2.0 * aux[1] - 1.0)
        c, s = jnp.cos(phi), jnp.sin(phi)
        rot = centre + jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]])
        gain = 1.0 + rr.KAPPA_UNIT * p.kappa if variant_scale else jnp.ones_like(p.kappa)  # the range scale
        r_adj = (data.r.reshape((-1,) + (1,) * (q.ndim - 2)) - off) / gain
        mean, chol = _trilaterate(q, r_adj, mask, jnp.exp(p.log_sigma) / gain)
        l11, l21, l22 = chol
        tri = jnp.stack([mean[0] + l11 * noise[0], mean[1] + l21 * noise[0] + l22 * noise[1]])
        log_h_tri = _logq(xy, mean, chol) - _logq(tri, mean, chol)
        pick = lambda k: move == k
        new_xy = jnp.where(pick(1), flip, jnp.where(pick(2), rot, tri))
        new = jnp.where(pick(0), walk, jnp.concatenate([new_xy, off[None]], 0))
        log_h = jnp.where(pick(3), log_h_tri, 0.0)
        return new, log_h, jnp.broadcast_to(move, log_h.shape)

    return SiteProposal(fn, n_aux=2, n_moves=len(MOVES), n_shared_aux=1)
