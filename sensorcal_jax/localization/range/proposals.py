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

import inspect
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.special import ndtr

from ...mcmc.base import Info, State, metropolis
from ...mcmc.coloured import BranchProposal, site_proposal
from ...mcmc.moves import scan_moves
from ...mcmc.single_site import SiteProposal, random_walk_move
from ...models.range import _EPS_D, MeasurementModel, RangeData, censored_potential, slot_potential

__all__ = [
    "ring_proposal",
    "ring_moves",
    "patch_table",
    "patch_delta",
    "patch_move",
    "patch_sweep",
    "patch_randomness",
    "circle_points",
    "range_estimate",
    "trilateration_log_q",
    "TRI_UNIFORM",
]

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
    return ndtr(x)


def _check_probs(p_rotate, p_reflect, p_trilat):
    if not (0 <= p_rotate and 0 <= p_reflect and 0 <= p_trilat and p_rotate + p_reflect + p_trilat < 1):
        raise ValueError(
            f"need p_rotate, p_reflect, p_trilat >= 0 with sum < 1, got {p_rotate}, {p_reflect}, {p_trilat}"
        )


def ring_moves(
    data: RangeData,
    active=None,
    p_rotate: float = 0.1,
    p_reflect: float = 0.1,
    p_trilat: float = 0.0,
    model: MeasurementModel | None = None,
) -> BranchProposal:
    """The move mixture above as a :class:`~sensorcal_jax.mcmc.coloured.BranchProposal`.

    The move type comes from the shared uniform aux[0] (``select``); each branch falls back to
    the random walk (move 0) for a site with too few eligible neighbours (or a frame-fixing site,
    for trilateration).  The coloured sweep runs one branch per colour class; ``ring_proposal``
    is the same mixture for the single-site sweep.
    """
    _check_probs(p_rotate, p_reflect, p_trilat)

    def select(shared):
        sel = shared[0]
        return jnp.where(
            sel >= 1.0 - p_reflect,
            2,
            jnp.where(
                sel >= 1.0 - p_rotate - p_reflect, 1, jnp.where(sel >= 1.0 - p_rotate - p_reflect - p_trilat, 3, 0)
            ),
        ).astype(jnp.int32)

    def eligible(i):
        nb = data.nbr[i]
        elig = (data.w[i] > 0) & (nb != i)
        if active is not None:
            elig = elig & (active[nb] > 0)
        return nb, elig, jnp.sum(elig)

    def fallback(ok, move_new, k, cur, noise, scale, coord_mask):
        new, log_h = move_new
        rw = random_walk_move(cur, noise, scale, coord_mask)
        zero = jnp.zeros(cur.shape[1:], cur.dtype)
        return (
            jnp.where(ok, new, rw),
            jnp.where(ok, log_h, zero),
            jnp.where(ok, jnp.full_like(zero, k, jnp.int32), zero.astype(jnp.int32)),
        )

    def rw_move(position, i, cur, noise, aux, scale, coord_mask):
        zero = jnp.zeros(cur.shape[1:], cur.dtype)
        return random_walk_move(cur, noise, scale, coord_mask), zero, zero.astype(jnp.int32)

    def rot_move(position, i, cur, noise, aux, scale, coord_mask):
        nb, elig, n = eligible(i)
        sj, _n = _pick(elig, aux[1])
        xj = _gather_rows(position, nb[sj])
        theta = math.pi * (2.0 * aux[3] - 1.0)
        v = cur - xj
        c, s = jnp.cos(theta), jnp.sin(theta)
        new = xj + jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]])
        return fallback(n >= 1, (new, jnp.zeros_like(theta)), 1, cur, noise, scale, coord_mask)

    def pair(elig, n, aux):
        sj, _n = _pick(elig, aux[1])
        karange = jnp.arange(elig.shape[0]).reshape((-1,) + (1,) * sj.ndim)
        elig2 = elig.reshape(karange.shape) & (karange != sj[None])
        idx = jnp.minimum(jnp.floor(aux[2] * (n - 1)), jnp.maximum(n - 2, 0)).astype(jnp.int32)
        cum = jnp.cumsum(elig2.astype(jnp.int32), axis=0)  # (K, *C)
        sk = jnp.clip(jnp.sum(cum < (idx + 1)[None], axis=0), 0, elig.shape[0] - 1)
        return sj, sk

    def ref_move(position, i, cur, noise, aux, scale, coord_mask):
        nb, elig, n = eligible(i)
        sj, sk = pair(elig, n, aux)
        xj = _gather_rows(position, nb[sj])
        xk = _gather_rows(position, nb[sk])
        u = xk - xj
        u = u / jnp.sqrt(jnp.sum(u * u, axis=0) + 1e-12)
        v = cur - xj
        new = xj + 2.0 * jnp.sum(v * u, axis=0) * u - v
        return fallback(n >= 2, (new, jnp.zeros(cur.shape[1:], cur.dtype)), 2, cur, noise, scale, coord_mask)

    def tri_move(position, i, cur, noise, aux, scale, coord_mask):
        nb, elig, n = eligible(i)
        frozen = jnp.any(coord_mask < 1)  # a frame-fixing site keeps a coordinate: no trilateration
        sj, sk = pair(elig, n, aux)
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
        log_h = trilateration_log_q(cur, cp, cm, var, lo, hi) - trilateration_log_q(new, cp, cm, var, lo, hi)
        return fallback((n >= 2) & ~frozen, (new, log_h), 3, cur, noise, scale, coord_mask)

    branches = (rw_move, rot_move, ref_move, tri_move)
    n_moves = 4 if p_trilat > 0 else 3
    return BranchProposal(select, branches[:n_moves], n_aux=4, n_moves=n_moves, n_shared_aux=1)


def ring_proposal(*args, **kwargs) -> SiteProposal:
    """The move mixture above for the single-site sweep: :func:`ring_moves`'s arguments (``model``, for move
    3's range estimates, defaults to gaussian_sqrt)."""
    return site_proposal(ring_moves(*args, **kwargs))


# help() and inspect.signature show ring_moves' parameters, not (*args, **kwargs)
ring_proposal.__signature__ = inspect.signature(ring_moves).replace(return_annotation=SiteProposal)


# ---------------------------------------------------------------------------
# Patch moves: rotate / reflect a connected patch of sensors as one block
# ---------------------------------------------------------------------------
#
# A patch is the ball of graph radius r about a centre sensor c in the reading graph, restricted
# to the free sensors (fixed nodes never move).  Move 0 rotates the whole patch about x_c by
# theta ~ U(-pi, pi); move 1 reflects it across the line through x_c and x_b, b one of c's
# neighbours (any node, in the patch or not: both points lie on the line, so neither moves).
# Centre, move type and b are drawn independently of the positions; given them, rotation by
# theta is undone by -theta (equally likely) and the reflection is its own inverse, both rigid
# (Lebesgue measure kept): a symmetric proposal, plain Metropolis.  Pairs inside the patch keep
# their distances (a rigid move), so only the patch-to-rest readings and the box priors change
# the density; the delta is nonetheless computed over every pair the patch touches (the
# within-patch pairs weighted 1/2, read from both ends), exactly the change of
# ``models.range.logdensity``.  One patch (centre, move) per step for all chains; each chain
# accepts or rejects on its own.  A folded region of a large network can so flip back in one
# accepted step where single-site moves would have to pass through the low-density fold.

PATCH_MOVES = ("rotate", "reflect")


def patch_table(nbr, fixed, radius: int = 1, max_size: int | None = None):
    """``(N, M)`` int32: row c the free nodes within ``radius`` hops of c (c first, then BFS order),
    padded with N; rows of fixed nodes are all padding.  ``max_size`` truncates a ball (BFS order:
    still a fixed set per centre, so the proposal stays symmetric)."""
    nbr = np.asarray(nbr)
    fixed = np.asarray(fixed, bool)
    n = nbr.shape[0]
    if isinstance(radius, bool) or not isinstance(radius, (int, np.integer)) or radius < 1:
        raise ValueError(f"patch radius must be an integer >= 1, got {radius!r}")
    rows = []
    for c in range(n):
        if fixed[c]:
            rows.append([])
            continue
        seen, frontier, order = {c}, [c], [c]
        for _ in range(radius):
            nxt = []
            for u in frontier:
                for v in nbr[u]:
                    v = int(v)
                    if v != u and v not in seen and not fixed[v]:
                        seen.add(v)
                        nxt.append(v)
            order += nxt
            frontier = nxt
        rows.append(order if max_size is None else order[:max_size])
    m = max(len(r) for r in rows) if rows else 1
    out = np.full((n, max(m, 1)), n, np.int32)
    for c, r in enumerate(rows):
        out[c, : len(r)] = r
    return out


def _patch_transform(kind, X, xc, xb, theta):
    """Rotate X (M, 2, *C) about xc (2, *C) by theta (*C), or reflect it across the line xc-xb."""
    v = X - xc[None]
    if kind == 0:
        c, s = jnp.cos(theta), jnp.sin(theta)
        return xc[None] + jnp.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1]], axis=1)
    u = xb - xc
    u = u / jnp.sqrt(jnp.sum(u * u, axis=0) + 1e-12)
    return xc[None] + 2.0 * jnp.sum(v * u[None], axis=1, keepdims=True) * u[None] - v


def patch_delta(model, data: RangeData, position, idx, new, active=None, terms=(True, True)):
    """log pi(position with rows ``idx`` (M,) set to ``new`` (M, 2, *C)) - log pi(position), in O(M K).

    idx: distinct node indices.  (:func:`patch_sweep` pads a patch by repeating its centre with
    weight 0; the centre is the pivot, so its repeated new value equals its own.)
    """
    return _patch_delta(model, data, position, idx, jnp.ones(idx.shape, position.dtype), new, active, terms)


def _patch_delta(model, data, position, idx, real, new, active, terms):
    n = position.shape[0]
    m = idx.shape[0]
    member = jnp.zeros((n,), position.dtype).at[idx].max(real)
    slot = jnp.zeros((n,), jnp.int32).at[idx].set(jnp.arange(m, dtype=jnp.int32))
    cs = position.shape[2:]
    bsh = (m, -1) + (1,) * len(cs)

    def side(nb):
        """(old, new) positions of the partners nb (M, K): in-patch partners move too."""
        old = position[nb]  # (M, K, 2, *C)
        inp = member[nb].reshape(nb.shape + (1,) * (1 + len(cs)))
        return old, jnp.where(inp > 0, new[slot[nb]], old), member[nb]

    def dist(a, b):
        return jnp.sqrt(jnp.sum((b - a[:, None]) ** 2, axis=2) + _EPS_D**2)  # (M, K, *C)

    X = position[idx]
    nb = data.nbr[idx]
    old_j, new_j, inside = side(nb)
    g = lambda a: a[idx].reshape(bsh)
    pot = lambda d: slot_potential(model, data, d, g, terms[1])
    wt = (1.0 - 0.5 * inside).reshape(bsh)
    if active is not None:
        wt = wt * jnp.maximum(active[idx][:, None], active[nb]).astype(position.dtype).reshape(bsh)
    out = jnp.sum(wt * (pot(dist(new, new_j)) - pot(dist(X, old_j))), axis=1)  # (M, *C)
    if terms[0]:
        cn = data.cnbr[idx]
        oc, ncn, insc = side(cn)
        wc = (1.0 - 0.5 * insc).reshape(bsh)
        if active is not None:
            wc = wc * jnp.maximum(active[idx][:, None], active[cn]).astype(position.dtype).reshape(bsh)
        cc = data.ccount[idx].reshape(bsh)
        out = out + jnp.sum(
            wc * (censored_potential(model, dist(new, ncn), cc) - censored_potential(model, dist(X, oc), cc)), axis=1
        )
    lo = data.lower[idx].reshape((m, 2) + (1,) * len(cs))
    hi = data.upper[idx].reshape((m, 2) + (1,) * len(cs))
    ok = jnp.all((new >= lo) & (new <= hi), axis=1)  # (M, *C)
    rs = real.reshape((m,) + (1,) * len(cs))
    inbox = jnp.all(ok | (rs == 0), axis=0)
    return jnp.where(inbox, jnp.sum(rs * out, axis=0), -jnp.inf)


class PatchRandomness(NamedTuple):
    centre: jax.Array  # (S,) int32 centre sensor of each step
    kind: jax.Array  # (S,) int32 0 = rotate, 1 = reflect
    b: jax.Array  # (S,) U(0, 1): picks the reflection's second point among c's neighbours
    theta: jax.Array  # (S, *C) rotation angle U(-pi, pi)
    log_u: jax.Array  # (S, *C)


def patch_randomness(key, centres, n_steps, chain_shape, p_reflect=0.5, dtype=jnp.float32) -> PatchRandomness:
    """Centres uniform over ``centres`` (the free sensors), move types, angles and log U for ``n_steps``."""
    kc, kk, kb, kt, ku = jax.random.split(key, 5)
    centres = jnp.asarray(centres, jnp.int32)
    c = centres[jax.random.randint(kc, (n_steps,), 0, centres.shape[0])]
    kind = (jax.random.uniform(kk, (n_steps,)) < p_reflect).astype(jnp.int32)
    b = jax.random.uniform(kb, (n_steps,), dtype)
    theta = math.pi * (2.0 * jax.random.uniform(kt, (n_steps,) + tuple(chain_shape), dtype) - 1.0)
    u = jax.random.uniform(ku, (n_steps,) + tuple(chain_shape), dtype, minval=1e-38, maxval=1.0)
    return PatchRandomness(c, kind, b, theta, jnp.log(u))


def patch_move(model, data: RangeData, patches, active=None, terms=(True, True)):
    """One patch move with its randomness given: ``step(state, centre, kind, b, theta, log_u) -> (state, Info)``.

    Rotates (kind 0) the patch of sensor ``centre`` about it by ``theta``, or reflects it (kind 1) across the
    line through the centre and one of its neighbours (picked by ``b``); accepted by ``mcmc.base.metropolis``.
    Info: accepted / proposed (*C,) of this move, ``extra = (kind made, centre)`` (a centre without
    neighbours only rotates)."""

    def step(state, c, kind, ub, theta, log_u):
        pos = state.position
        n = pos.shape[0]
        idx = patches[c]
        real = (idx < n).astype(pos.dtype)
        idc = jnp.where(idx < n, idx, c)  # padding rows: the centre again (the pivot: never moves)
        X = pos[idc]
        xc = pos[c]
        nb = data.nbr[c]
        elig = (nb != c) & (data.w[c] > 0)
        k = jnp.maximum(jnp.sum(elig), 1)
        sel = jnp.minimum(jnp.floor(ub * k).astype(jnp.int32), k - 1)
        bi = nb[jnp.searchsorted(jnp.cumsum(elig.astype(jnp.int32)), sel + 1, side="left")]
        xb = pos[bi]
        kind = jnp.where(jnp.sum(elig) > 0, kind, 0)  # a centre without neighbours only rotates
        Y = jax.lax.switch(
            kind, [lambda: _patch_transform(0, X, xc, xb, theta), lambda: _patch_transform(1, X, xc, xb, theta)]
        )
        delta = _patch_delta(model, data, pos, idc, real, Y, active, terms)
        value, accept = metropolis(log_u, delta, Y, X)
        pos = pos.at[idc].set(value)
        logd = state.logdensity + jnp.where(accept, delta, 0.0)
        return State(pos, logd), Info(accept, jnp.ones((), pos.dtype), extra=(kind, c))

    return step


def _count_at_centre(tot: Info, info: Info, x) -> Info:
    """Scatter one patch move's counts into the (2, N, *C) totals at (kind made, centre)."""
    kind, c = info.extra
    acc = tot.accepted.at[kind, c].add(info.accepted.astype(tot.accepted.dtype))
    return Info(acc, tot.proposed.at[kind, c].add(info.proposed))


def patch_sweep(
    model, data: RangeData, patches, centres, n_steps: int, active=None, terms=(True, True), p_reflect: float = 0.5
):
    """``kernel(key, state, params=None) -> (state, Info)``: ``n_steps`` patch moves (:func:`patch_move`), one
    after another (``mcmc.moves.scan_moves`` over :func:`patch_randomness` drawn from the key).

    patches: :func:`patch_table`; centres: the free sensors (int array); Info accepted / proposed:
    (2, N, *C) per move type (rotate, reflect), counted at the centre.  ``params`` is ignored (nothing to tune).
    """
    step = patch_move(model, data, patches, active, terms)

    def sweep(key, state, params=None):
        pos = state.position
        cs = pos.shape[2:]
        rnd = patch_randomness(key, centres, n_steps, cs, p_reflect, pos.dtype)
        z = jnp.zeros((2, pos.shape[0]) + tuple(cs), pos.dtype)
        state = State(pos, state.logdensity)
        return scan_moves(step, state, tuple(rnd), Info(z, z), _count_at_centre)

    return sweep
