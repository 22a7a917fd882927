"""The Laplace Gaussian of a range network about its MAP point, as the mass matrix of a whole-network HMC move.

A network localized from a few anchors is floppy at large scale: a far region can bend or turn by
a little as a whole at almost no cost in any one reading, so the posterior's widest directions
are smooth distortions shared by hundreds of sensors.  A site-by-site sweep (or a patch move) only
drifts along them, about one hop per many sweeps.  This move follows them: blackjax HMC on all
free sensors at once, in coordinates whitened by the Laplace precision H at the MAP point
(``x = x_now + S delta``, ``S = L^-T`` for H = L L^T, a linear map: no Jacobian), so the mass
matrix is the Laplace covariance and one trajectory of ``n_steps`` leapfrog steps crosses the
posterior's widest directions as easily as its narrowest.  The target is the model's own density;
H only shapes the proposal, so the chain is exact for any H.

H is the exact Hessian of the pair potentials (uncensored and censored readings, negative
information) at the MAP point, or where that is not positive definite the Fisher information of
the readings plus the censored readings' Hessian (positive semi-definite term by term).  The box
priors are hard walls: a trajectory that meets a sensor's box edge is reflected there (the
momentum mirrored in the wall's plane, Neal 2011 §5.1), which keeps the leapfrog map reversible
and volume-preserving, so the move stays exact and a sensor near the edge of the area moves with
the rest instead of ending every trajectory outside its box.

The factor is dense (2F x 2F floats for F moving sensors): offered up to :data:`MAX_FREE` free
sensors (268 MB there).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

from ...mcmc import runner
from ...mcmc.moves import MoveInfo
from ...mcmc.reflective_hmc import (  # the core's; re-exported here, where they were first
    MAX_REFLECTIONS,
    numpy_reflective_drift,
    reflective_drift,
    reflective_verlet,
    whitened_hmc,
)
from ...mcmc.single_site import SingleSiteState
from ...models.range import _EPS_D, censored_potential, logdensity, pair_potential
from . import metrics, metrics_sparse

__all__ = [
    "MAX_FREE",
    "TARGET_ACCEPT",
    "MAX_REFLECTIONS",
    "reading_pairs",
    "range_fim",
    "pair_hessian",
    "laplace_precision",
    "laplace_factor",
    "reflective_drift",
    "numpy_reflective_drift",
    "reflective_verlet",
    "laplace_kernel",
    "laplace_move",
    "whitened_hmc",
]

#: the acceptance the HMC step size is tuned to
TARGET_ACCEPT = 0.65
#: a leapfrog step meeting more box walls than this is rejected (the reverse step meets as many: still exact)

#: the dense Laplace factors are offered up to this many free sensors
MAX_FREE = 4096


def _slot_pairs(nbr, *tables):
    """(i, j, [table values]) of the neighbour-table slots (i, nbr[i, k]) with i < j, i.e. each pair once (it
    sits in both rows), padding slots (j = i) dropped; the (N, K) tables flattened alike, float64."""
    nbr = np.asarray(nbr)
    n = nbr.shape[0]
    i = np.repeat(np.arange(n), nbr.shape[1])
    j = nbr.reshape(-1)
    keep = (i < j) & (j < n)
    return i[keep], j[keep], [np.asarray(t, np.float64).reshape(-1)[keep] for t in tables]


def reading_pairs(data):
    """(i, j, counts) of every pair with uncensored readings, i < j, from a RangeData's neighbour tables
    (``w`` is the pair's count of readings)."""
    i, j, (c,) = _slot_pairs(data.nbr, data.w)
    return i[c > 0], j[c > 0], c[c > 0]


def range_fim(data, x, fixed, model):
    """The Fisher information (sparse, 2F x 2F over the free nodes' (x, y), in node order) of the readings
    at positions x (N, 2)."""
    i, j, c = reading_pairs(data)
    J, _ = metrics_sparse.sparse_fim(
        np.asarray(x, float), ~np.asarray(fixed, bool), i, j, c, lambda d: metrics.fisher_information_range(d, model)
    )
    return J


def _pair_blocks(x, i, j, d1, d2):
    """2 x 2 Hessian blocks h (M, 2, 2) of -phi(|x_i - x_j|) for pair potentials with derivatives d1 = phi',
    d2 = phi'' at the pairs' distances: h = -(phi'' u u^T + phi' / d (I - u u^T))."""
    diff = x[i] - x[j]
    d = np.sqrt(np.sum(diff * diff, axis=1) + _EPS_D**2)  # the model's smoothed distance
    u = diff / d[:, None]  # its gradient (|u| < 1), and (I - u u^T) / d its Hessian
    uu = u[:, :, None] * u[:, None, :]
    return -(d2[:, None, None] * uu + (d1 / d)[:, None, None] * (np.eye(2) - uu))


def _potential_derivatives(model, data, x):
    """(i, j, phi', phi'') of every uncensored and (separately) censored pair slot, i < j, at positions x, from
    the model's own pair potentials (``models.range``), each pair once."""
    out = []
    for nbr, stats, fn in (
        (
            data.nbr,
            (data.w, data.rbar, data.q, data.lsum, data.neg),
            lambda d, w, rb, q, ls, ng: pair_potential(
                model, d, w, rb, q, ls, ng, data.max_range, data.neg_width, True
            ),
        ),
        (data.cnbr, (data.ccount,), lambda d, c: censored_potential(model, d, c)),
    ):
        i, j, st = _slot_pairs(nbr, *stats)
        keep = (st[0] > 0) | (st[-1] > 0)  # readings, or (w, ..., neg) negative information
        i, j, st = i[keep], j[keep], [a[keep] for a in st]
        d = np.sqrt(np.sum((x[i] - x[j]) ** 2, axis=1) + _EPS_D**2)
        with jax.enable_x64(True):
            g = jax.vmap(jax.grad(fn))
            h = jax.vmap(jax.grad(jax.grad(fn)))
            out.append((i, j, np.asarray(g(d, *st)), np.asarray(h(d, *st))))
    return out


def _assemble(blocks_list, n, free):
    """Dense (2F, 2F) matrix over the free coordinates from pair blocks [(i, j, h (M, 2, 2))]."""
    pos = -np.ones(n, np.int64)
    pos[free] = np.arange(free.size)
    H = np.zeros((2 * free.size, 2 * free.size))
    for i, j, h in blocks_list:
        for a, b, sign in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
            ok = (pos[a] >= 0) & (pos[b] >= 0)
            r = 2 * pos[a[ok]][:, None, None] + np.arange(2)[None, :, None]
            c = 2 * pos[b[ok]][:, None, None] + np.arange(2)[None, None, :]
            np.add.at(H, (np.broadcast_to(r, h[ok].shape), np.broadcast_to(c, h[ok].shape)), sign * h[ok])
    return 0.5 * (H + H.T)


def _hessian(data, x, fixed, model):
    fixed = np.asarray(fixed, bool)
    x = np.asarray(x, float)
    free = np.flatnonzero(~fixed)
    (i, j, g1, g2), (ci, cj, c1, c2) = _potential_derivatives(model, data, x)
    cens = (ci, cj, _pair_blocks(x, ci, cj, c1, c2))
    return _assemble([(i, j, _pair_blocks(x, i, j, g1, g2)), cens], fixed.size, free), cens


def pair_hessian(data, x, fixed, model):
    """The exact Hessian (dense, 2F x 2F over the free nodes' (x, y), node order) of the negative log density at
    positions x (N, 2), box priors aside: what ``jax.hessian`` of ``-models.range.logdensity`` gives inside the
    boxes, in O(readings) from each pair potential's first two derivatives."""
    return _hessian(data, x, fixed, model)[0]


def laplace_precision(data, x, fixed, model):
    """(precision (2F, 2F) dense over the free coordinates, Cholesky factor L, which) at positions x (N, 2):
    the exact Hessian of the negative log density without its box priors (every pair potential's
    phi'' u u^T + phi'/d (I - u u^T), the censored readings' and negative information's included) when it is
    positive definite there ("hessian"); else the Fisher information of the uncensored readings plus the
    censored readings' Hessian, positive semi-definite term by term ("fisher"); ValueError when that is
    singular too."""
    fixed = np.asarray(fixed, bool)
    free = np.flatnonzero(~fixed)
    H, cens = _hessian(data, x, fixed, model)
    try:
        return H, np.linalg.cholesky(H), "hessian"
    except np.linalg.LinAlgError:
        pass
    J = range_fim(data, x, fixed, model).toarray() + _assemble([cens], fixed.size, free)
    J = 0.5 * (J + J.T)
    try:
        return J, np.linalg.cholesky(J), "fisher"
    except np.linalg.LinAlgError:
        dead = sorted({int(free[k // 2]) for k in np.flatnonzero(np.diag(J) <= 0)})
        raise ValueError(
            "laplace moves: the Fisher information of the readings at the MAP point is singular "
            + (
                f"(nodes {dead[:10]} have no reading)"
                if dead
                else "(some direction is pinned by no reading: a sensor with one partner, or a part of "
                "the network joined to the rest by fewer than 3 readings)"
            )
            + "; set laplace_moves: 0"
        ) from None


def laplace_factor(data, x, fixed, model, max_free: int = MAX_FREE):
    """(S (2N, 2F), which) for :func:`laplace_kernel` on positions (N, 2, chains): ``S S^T`` the Laplace covariance
    H^-1 of the F free sensors' coordinates (H of :func:`laplace_precision` at x (N, 2), ``which`` its kind), zero
    rows for the fixed nodes.  Raises ValueError above ``max_free`` free sensors or when no positive definite
    precision is found."""
    fixed = np.asarray(fixed, bool)
    x = np.asarray(x, float)
    n = fixed.size
    if x.shape != (n, 2) or not np.all(np.isfinite(x)):
        raise ValueError(f"laplace_factor: the point must be finite of shape ({n}, 2), got {x.shape}")
    free = np.flatnonzero(~fixed)
    if free.size == 0:
        raise ValueError("laplace_factor: no free sensor")
    if free.size > max_free:
        raise ValueError(
            f"laplace moves: {free.size} free sensors; the dense Laplace factor is offered up to "
            f"{max_free} ({(2 * free.size) ** 2 * 4 / 2**30:.1f} GiB here); set laplace_moves: 0"
        )
    _, L, which = laplace_precision(data, x, fixed, model)
    S_f = scipy.linalg.solve_triangular(L.T, np.eye(L.shape[0]), lower=False)  # L^-T
    rows = (2 * free[:, None] + np.arange(2)).reshape(-1)  # free coordinate k -> flat position row
    S = np.zeros((2 * n, S_f.shape[1]))
    S[rows] = S_f
    return S, which


def laplace_move(model, data, S, n_steps: int = 8, active=None, terms=(True, True)):
    """One HMC move of every particle: ``move(key, state, step_size) -> (state, Info)`` (a kernel of the core's
    contract); ``n_steps`` leapfrog steps in the whitened displacement ``delta`` of ``x = x_now + S delta``
    (S (2N, F) of :func:`laplace_factor`), identity mass matrix there, trajectories reflected at the box walls
    (:func:`reflective_verlet`), accepted by blackjax's HMC test.  Info: one row, accepted and proposed (and
    candidates) per particle (a divergent trajectory is a rejected one)."""
    n = data.nbr.shape[0]
    F = S.shape[1]
    lo, hi = data.lower.reshape(-1), data.upper.reshape(-1)

    def move(k, st, step_size):
        x = st.position
        P = x.shape[-1]

        def chain(kk, xc):  # xc (N, 2): one particle
            def logd(delta):
                return logdensity(model, data, (xc + (S @ delta).reshape(n, 2))[..., None], active, terms)[0]

            hmc = whitened_hmc(logd, S, xc.reshape(-1), lo, hi, step_size, n_steps, x.dtype)
            s0 = hmc.init(jnp.zeros(F, x.dtype))
            s1, info = hmc.step(kk, s0)
            return xc + (S @ s1.position).reshape(n, 2), s1.logdensity - s0.logdensity, info.is_accepted

        x1, gain, acc = jax.vmap(chain, in_axes=(0, 2), out_axes=(2, 0, 0))(jax.random.split(k, P), x)
        x = jnp.where(acc[None, None, :], x1, x)  # rejected: the old position bit for bit
        logd = st.logdensity + jnp.where(acc, gain, 0.0)
        one = jnp.ones(acc.shape, jnp.int32)[None]
        return SingleSiteState(x, logd), MoveInfo(acc.astype(jnp.int32)[None], one, one)

    return move


def laplace_kernel(model, data, S, n_moves: int, n_steps: int = 8, active=None, terms=(True, True)):
    """``kernel(key, state, step_size) -> (state, MoveInfo)``: ``n_moves`` :func:`laplace_move` moves of every
    particle of positions (N, 2, P), one chain per particle, run by ``mcmc.runner.run_steps`` (move ``j``
    keyed ``split(key, n_moves)[j]``).  MoveInfo: one row, accepted and proposed per particle, summed."""
    move = laplace_move(model, data, S, n_steps, active, terms)

    def kernel(key, state, step_size):
        return runner.run_steps(move, key, state, step_size, n_moves, lambda info: info, split_keys=True)

    return kernel
