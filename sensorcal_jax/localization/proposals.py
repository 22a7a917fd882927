"""Geometric single-site proposals for range-only localization.

A range posterior for one sensor, given localized neighbours, is a product of
rings; a Gaussian random walk tuned to the ring's width crawls around it, and
cannot jump to the mirror image of a flip ambiguity.  ``ring_proposal`` mixes
three symmetric moves for sensor i:

0. Gaussian random walk x' = x + s * eps (tuned scale s, probability 1 - p_rot - p_ref)
1. rotation about a localized neighbour j: x' = x_j + R(theta) (x - x_j),
   theta ~ U(-pi, pi): keeps d_ij, moves along the ring of j (probability p_rot)
2. reflection across the line through two localized neighbours j, k: keeps
   d_ij and d_ik, flips the sensor to the mirror solution (probability p_ref)

The move type is drawn once per step for all chains (``n_shared_aux=1``), so
``lax.switch`` evaluates only the chosen move; a random-walk step then costs a
random walk (computing every branch for every chain made the mixture 2-4x
slower per proposal).

Why this is plain Metropolis (no Hastings correction): the move type and the
neighbours j, k are drawn from distributions that depend only on the data and
the stage's active set, never on positions; given them, a rotation by theta is
undone by -theta (equally likely) and a reflection is its own inverse, and both
preserve Lebesgue measure.  ``tests/test_pslp.py`` checks invariance against a
grid-quadrature posterior.  A site with fewer eligible neighbours than a move
needs falls back to the random walk (and is counted as move 0).
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from ..mcmc.single_site import SiteProposal, random_walk_move
from ..models.range import RangeData

__all__ = ["ring_proposal"]


def _pick(eligible, u):
    """Index of the floor(u * n)-th True slot of ``eligible`` (K,), per chain (u: (*C,))."""
    n = jnp.sum(eligible)
    idx = jnp.minimum(jnp.floor(u * n), jnp.maximum(n - 1, 0)).astype(jnp.int32)
    cum = jnp.cumsum(eligible.astype(jnp.int32))
    return jnp.searchsorted(cum, idx + 1, side="left"), n


def _gather_rows(position, rows):
    """position (N, 2, *C), rows (*C,) int -> (2, *C): position[rows[c], :, c] per chain."""
    n, d = position.shape[:2]
    c_shape = position.shape[2:]
    flat = position.reshape(n, d, -1)
    r = rows.reshape(-1)
    out = flat[r, :, jnp.arange(r.shape[0])]  # (C, 2)
    return out.T.reshape((d,) + c_shape)


def ring_proposal(data: RangeData, active=None, p_rotate: float = 0.1, p_reflect: float = 0.1) -> SiteProposal:
    if not (0 <= p_rotate and 0 <= p_reflect and p_rotate + p_reflect < 1):
        raise ValueError(f"need p_rotate, p_reflect >= 0 with sum < 1, got {p_rotate}, {p_reflect}")

    def fn(position, i, cur, noise, aux, scale, coord_mask):
        if cur.ndim == 1:  # a single chain: add a chain axis of 1
            new, lh, mv = fn(position[..., None], i, cur[:, None], noise[:, None], aux[:, None],
                             jnp.reshape(scale, (1,)), coord_mask)
            return new[:, 0], lh[0], mv[0]
        zero = jnp.zeros(cur.shape[1:], cur.dtype)
        nb = data.nbr[i]
        elig = (data.w[i] > 0) & (nb != i)
        if active is not None:
            elig = elig & (active[nb] > 0)
        n = jnp.sum(elig)
        # aux[0] is shared by all chains (n_shared_aux = 1): one move type per step, so
        # lax.switch computes only that move (random-walk steps cost a random walk)
        sel = aux[0].reshape(-1)[0]
        want = jnp.where(sel >= 1.0 - p_reflect, 2, jnp.where(sel >= 1.0 - p_rotate - p_reflect, 1, 0))
        kind = jnp.where((want == 1) & (n < 1), 0, jnp.where((want == 2) & (n < 2), 0, want))

        def rw_move(_):
            return random_walk_move(cur, noise, scale, coord_mask), zero.astype(jnp.int32)

        def rot_move(_):
            sj, _n = _pick(elig, aux[1])
            xj = _gather_rows(position, nb[sj])
            theta = math.pi * (2.0 * aux[3] - 1.0)
            v = cur - xj
            c, s = jnp.cos(theta), jnp.sin(theta)
            return xj + jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]]), jnp.ones_like(zero, jnp.int32)

        def ref_move(_):
            sj, _n = _pick(elig, aux[1])
            karange = jnp.arange(nb.shape[0]).reshape((-1,) + (1,) * sj.ndim)
            elig2 = elig.reshape(karange.shape) & (karange != sj[None])
            idx = jnp.minimum(jnp.floor(aux[2] * (n - 1)), jnp.maximum(n - 2, 0)).astype(jnp.int32)
            cum = jnp.cumsum(elig2.astype(jnp.int32), axis=0)  # (K, *C)
            sk = jnp.sum(cum < (idx + 1)[None], axis=0)
            xj = _gather_rows(position, nb[sj])
            xk = _gather_rows(position, nb[jnp.clip(sk, 0, nb.shape[0] - 1)])
            u = xk - xj
            u = u / jnp.sqrt(jnp.sum(u * u, axis=0) + 1e-12)
            v = cur - xj
            return xj + 2.0 * jnp.sum(v * u, axis=0) * u - v, jnp.full_like(zero, 2, jnp.int32)

        new, move = jax.lax.switch(kind, (rw_move, rot_move, ref_move), None)
        return new, zero, move

    return SiteProposal(fn, n_aux=4, n_moves=3, n_shared_aux=1)
