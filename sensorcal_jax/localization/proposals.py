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
3. trilateration (probability p_tri): for two localized neighbours j, k, the
   two intersections c+-  of the circles |x - x_j| = rho_ij, |x - x_k| = rho_ik
   (rho = the pair's mean reading; exp(mean log reading) for log-normal data;
   the foot of the radical line when the circles miss); x' = c_s + tau eps
   with s = +- at random, tau^2 = sd(rho_ij)^2 / w_ij + sd(rho_ik)^2 / w_ik, or,
   with probability ``TRI_UNIFORM``, x' uniform over the site's prior box (a
   defensive component: it keeps q(x) >= TRI_UNIFORM / area, so a chain
   stranded in a far corner mode can still accept the jump back).  An
   independence-type move (it does not look at x) that jumps between the
   separated modes of a ring posterior, which the walk and the rotation
   cannot cross (e.g. a sensor that sees only four beacons near the centre,
   Ch.6 §3's first stage); Hastings factor q(x) / q(x'),
   q(y) = TRI_UNIFORM / area + (1 - TRI_UNIFORM) (N(y; c+, tau^2) + N(y; c-, tau^2)) / 2.

The move type is drawn once per step for all chains (``n_shared_aux=1``), so
``lax.switch`` evaluates only the chosen move; a random-walk step then costs a
random walk (computing every branch for every chain made the mixture 2-4x
slower per proposal).

Why moves 1-2 are plain Metropolis (no Hastings correction): the move type and the
neighbours j, k are drawn from distributions that depend only on the data and
the stage's active set, never on positions; given them, a rotation by theta is
undone by -theta (equally likely) and a reflection is its own inverse, and both
preserve Lebesgue measure.  Move 3's proposal density q depends only on the
other sites and the data (fixed during the step), so q(x)/q(x') is the exact
Hastings factor.  ``tests/test_pslp.py`` checks invariance against a
grid-quadrature posterior.  A site with fewer eligible neighbours than a move
needs falls back to the random walk (and is counted as move 0).
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from ..mcmc.single_site import SiteProposal, random_walk_move
from ..models.range import MeasurementModel, RangeData

__all__ = ["ring_proposal", "circle_points", "range_estimate", "trilateration_log_q", "TRI_UNIFORM"]

#: weight of the uniform-over-the-box component of the trilateration proposal
TRI_UNIFORM = 0.1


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


def range_estimate(model: MeasurementModel | None, rbar, w, xp=jnp):
    """(rho, var) of a pair from its statistics (``MeasurementModel.range_estimate``); None = gaussian_sqrt."""
    return (model or MeasurementModel()).range_estimate(rbar, w, xp)


def circle_points(xj, xk, rj, rk, xp=jnp):
    """The two intersections of circles (xj, rj), (xk, rk), shape (2, ...) each, coordinates first.

    Where the circles miss (or one holds the other) both points are the foot of
    the radical line on the centre line, i.e. the closest compromise.
    """
    u = xk - xj
    dd = xp.sqrt(xp.sum(u * u, axis=0) + 1e-12)
    u = u / dd
    a = (rj * rj - rk * rk + dd * dd) / (2.0 * dd)
    h = xp.sqrt(xp.maximum(rj * rj - a * a, 0.0))
    perp = xp.stack([-u[1], u[0]])
    base = xj + a * u
    return base + h * perp, base - h * perp


def trilateration_log_q(y, cp, cm, var, lo, hi, xp=jnp):
    """log q(y) of move 3 (y, cp, cm: (2, ...); var: (...); lo, hi: (2,) the site's box)."""
    lp = -0.5 * xp.sum((y - cp) ** 2, axis=0) / var
    lm = -0.5 * xp.sum((y - cm) ** 2, axis=0) / var
    m = xp.maximum(lp, lm)
    log_gauss = m + xp.log(0.5 * xp.exp(lp - m) + 0.5 * xp.exp(lm - m)) - xp.log(2.0 * math.pi * var)
    area = xp.prod(hi - lo)
    sh = (2,) + (1,) * (y.ndim - 1)
    inside = xp.all((y >= lo.reshape(sh)) & (y <= hi.reshape(sh)), axis=0)
    log_unif = xp.where(inside, math.log(TRI_UNIFORM) - xp.log(area), -xp.inf)
    return xp.logaddexp(log_unif, math.log1p(-TRI_UNIFORM) + log_gauss)


def uniform_in_box(noise, lo, hi, xp=jnp):
    """A uniform point of the box [lo, hi] from standard normal ``noise`` (2, ...) via Phi."""
    ndtr = jax.scipy.special.ndtr if xp is jnp else _np_ndtr
    sh = (2,) + (1,) * (noise.ndim - 1)
    return lo.reshape(sh) + (hi - lo).reshape(sh) * ndtr(noise)


def _np_ndtr(x):
    from scipy.special import ndtr

    return ndtr(x)


def _check_probs(p_rotate, p_reflect, p_trilat):
    if not (0 <= p_rotate and 0 <= p_reflect and 0 <= p_trilat and p_rotate + p_reflect + p_trilat < 1):
        raise ValueError(f"need p_rotate, p_reflect, p_trilat >= 0 with sum < 1, got {p_rotate}, {p_reflect}, "
                         f"{p_trilat}")


def ring_proposal(data: RangeData, active=None, p_rotate: float = 0.1, p_reflect: float = 0.1,
                  p_trilat: float = 0.0, model: MeasurementModel | None = None) -> SiteProposal:
    """The move mixture above; ``model`` (for move 3's range estimates) defaults to gaussian_sqrt."""
    _check_probs(p_rotate, p_reflect, p_trilat)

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
        want = jnp.where(sel >= 1.0 - p_reflect, 2, jnp.where(sel >= 1.0 - p_rotate - p_reflect, 1,
                         jnp.where(sel >= 1.0 - p_rotate - p_reflect - p_trilat, 3, 0)))
        frozen = jnp.any(coord_mask < 1)  # a frame-fixing site keeps a coordinate: no trilateration
        kind = jnp.where((want == 1) & (n < 1), 0, jnp.where(((want == 2) | (want == 3)) & (n < 2), 0, want))
        kind = jnp.where((kind == 3) & frozen, 0, kind)

        # every branch returns (new, log Hastings factor, move type)
        def rw_move(_):
            return random_walk_move(cur, noise, scale, coord_mask), zero, zero.astype(jnp.int32)

        def rot_move(_):
            sj, _n = _pick(elig, aux[1])
            xj = _gather_rows(position, nb[sj])
            theta = math.pi * (2.0 * aux[3] - 1.0)
            v = cur - xj
            c, s = jnp.cos(theta), jnp.sin(theta)
            return xj + jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]]), zero, jnp.ones_like(zero, jnp.int32)

        def pair():
            sj, _n = _pick(elig, aux[1])
            karange = jnp.arange(nb.shape[0]).reshape((-1,) + (1,) * sj.ndim)
            elig2 = elig.reshape(karange.shape) & (karange != sj[None])
            idx = jnp.minimum(jnp.floor(aux[2] * (n - 1)), jnp.maximum(n - 2, 0)).astype(jnp.int32)
            cum = jnp.cumsum(elig2.astype(jnp.int32), axis=0)  # (K, *C)
            sk = jnp.clip(jnp.sum(cum < (idx + 1)[None], axis=0), 0, nb.shape[0] - 1)
            return sj, sk

        def ref_move(_):
            sj, sk = pair()
            xj = _gather_rows(position, nb[sj])
            xk = _gather_rows(position, nb[sk])
            u = xk - xj
            u = u / jnp.sqrt(jnp.sum(u * u, axis=0) + 1e-12)
            v = cur - xj
            return xj + 2.0 * jnp.sum(v * u, axis=0) * u - v, zero, jnp.full_like(zero, 2, jnp.int32)

        def tri_move(_):
            sj, sk = pair()
            xj = _gather_rows(position, nb[sj])
            xk = _gather_rows(position, nb[sk])
            rj, vj = range_estimate(model, data.rbar[i][sj], data.w[i][sj])
            rk, vk = range_estimate(model, data.rbar[i][sk], data.w[i][sk])
            cp, cm = circle_points(xj, xk, rj, rk)
            var = vj + vk
            lo, hi = data.lower[i], data.upper[i]
            u = (aux[3] - TRI_UNIFORM) / (1.0 - TRI_UNIFORM)
            gauss = jnp.where(u < 0.5, cp, cm) + jnp.sqrt(var) * noise
            new = jnp.where(aux[3] < TRI_UNIFORM, uniform_in_box(noise, lo, hi), gauss)
            log_h = (trilateration_log_q(cur, cp, cm, var, lo, hi)
                     - trilateration_log_q(new, cp, cm, var, lo, hi))
            return new, log_h, jnp.full_like(zero, 3, jnp.int32)

        branches = (rw_move, rot_move, ref_move, tri_move)
        return jax.lax.switch(kind, branches[: 4 if p_trilat > 0 else 3], None)

    return SiteProposal(fn, n_aux=4, n_moves=4 if p_trilat > 0 else 3, n_shared_aux=1)
