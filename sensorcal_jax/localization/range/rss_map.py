"""The RSS posterior's mode, its Laplace approximation and the evidence of a shadowing variant.

Free coordinates theta = (the unknown nodes' positions, flattened; the channel z of
:mod:`sensorcal_jax.models.rss`).  :func:`fit_map` maximises the log posterior in float64 with SciPy's
L-BFGS-B (the positions bounded by the prior box, P0 by its prior), from a start that uses no truth (the
MDS-MAP positions and the anchor-fitted channel, :mod:`~sensorcal_jax.localization.range.rss_peers`).  The
Laplace approximation is the Gaussian with the inverse Hessian of the negative log posterior at the mode; its
evidence

    log p(readings | variant) ~ log p(readings, theta_hat) + k/2 log(2 pi) - 1/2 log det H

(k free coordinates; the prior normalised, the unknown nodes uniform over their box) is what chooses the
variant without the truth: a variant's extra parameters (rho, nu, 2N gains) must pay for themselves by
Occam's factor, as the thesis' Level Two does for the number of agents.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

from ...models import rss

__all__ = [
    "RSSModel",
    "MapResult",
    "build_model",
    "fit_map",
    "laplace",
    "hessian_fd",
    "free_to_position",
    "position_to_free",
]


class RSSModel(NamedTuple):
    """One variant's model of one problem: the statistics, the layout, the prior, the free nodes."""

    data: rss.RSSData
    layout: rss.ChannelLayout
    prior: rss.RSSPrior
    unknown: np.ndarray  # (U,) int: the nodes sampled
    anchor_xy: np.ndarray  # (N, 2) the anchors' positions (NaN elsewhere)
    log_box_area: float  # sum over the unknown nodes of log(box area): the position prior's normaliser


class MapResult(NamedTuple):
    theta: np.ndarray  # (k,) free coordinates at the mode
    positions: np.ndarray  # (N, 2)
    z: np.ndarray  # (K,) channel at the mode
    logpost: float  # log p(readings, theta_hat), the prior normalised
    cov: np.ndarray  # (k, k) Laplace covariance
    log_evidence: float
    converged: bool
    iterations: int


def build_model(problem, variant: rss.RSSVariant, prior: rss.RSSPrior | None = None, area=None) -> RSSModel:
    """The model of an ``RSSProblem`` (io/rss.py) under ``variant``; ``area`` the unknown nodes' prior box
    (default: the problem's)."""
    prior = prior or rss.RSSPrior()
    n = problem.n_nodes
    anchors = np.asarray(problem.anchors, bool)
    area = np.asarray(problem.area if area is None else area, float)
    lower, upper = np.tile(area[0], (n, 1)), np.tile(area[1], (n, 1))
    axy = np.asarray(problem.anchor_positions, float)
    lower[anchors], upper[anchors] = axy[anchors], axy[anchors]
    data, rho_active = rss.build_rss_data(
        problem.tx, problem.rx, problem.rss_db, n, variant.shared, lower, upper, anchors
    )
    layout = rss.ChannelLayout(n, variant, rho_active)
    unknown = np.flatnonzero(~anchors)
    log_area = float(len(unknown) * np.log(np.prod(area[1] - area[0])))
    return RSSModel(data, layout, prior, unknown, axy, log_area)


def free_to_position(model: RSSModel, theta, xp=jnp):
    """theta (k, *C) -> the packed core position (N + channel sites, 2, *C)."""
    U = len(model.unknown)
    chains = theta.shape[1:]
    base = np.where(np.isnan(model.anchor_xy), 0.0, model.anchor_xy)
    x = jnp.broadcast_to(jnp.asarray(base, theta.dtype).reshape((-1, 2) + (1,) * len(chains)), base.shape + chains)
    x = x.at[model.unknown].set(theta[: 2 * U].reshape((U, 2) + chains))
    return rss.pack(x, theta[2 * U :])


def position_to_free(model: RSSModel, position):
    """The inverse of :func:`free_to_position`: (S, 2, *C) -> (k, *C)."""
    x, z = rss.unpack(position, model.layout)
    U = len(model.unknown)
    return jnp.concatenate([x[model.unknown].reshape((2 * U,) + x.shape[2:]), z])


def _as64(model: RSSModel) -> rss.RSSData:
    f = lambda a: a.astype(jnp.float64) if jnp.issubdtype(a.dtype, jnp.floating) else a
    return jax.tree_util.tree_map(f, model.data)


def _theta_to_position(theta, base, unknown):
    """:func:`free_to_position` with the anchors' base positions and the unknown nodes as traced arrays."""
    U = unknown.shape[0]
    chains = theta.shape[1:]
    x = jnp.broadcast_to(base.astype(theta.dtype).reshape((-1, 2) + (1,) * len(chains)), base.shape + chains)
    x = x.at[unknown].set(theta[: 2 * U].reshape((U, 2) + chains))
    return rss.pack(x, theta[2 * U :])


@functools.partial(jax.jit, static_argnames=("layout", "prior"))
def _neg_logpost_vg(theta, d, base, unknown, log_box_area, layout, prior):
    """(-log posterior, gradient) at theta (k,): one compiled program per layout, prior and shapes, shared by
    every fit of a model of those shapes (a fresh ``jax.jit`` per fit compiled it again each time)."""

    def f(th):
        pos = _theta_to_position(th[:, None], base, unknown)
        return -(rss.logdensity(pos, d, layout, prior)[0] - log_box_area)

    return jax.value_and_grad(f)(theta)


def _value_and_grad(model: RSSModel):
    """theta (k,) float64 -> (-log posterior, its gradient), the prior normalised; call inside an x64 context.
    The statistics are an argument of the compiled program, not constants in it."""
    data = _as64(model)
    base = jnp.asarray(np.where(np.isnan(model.anchor_xy), 0.0, model.anchor_xy), jnp.float64)
    unknown = jnp.asarray(model.unknown)
    log_area = jnp.asarray(model.log_box_area, jnp.float64)

    def fun(theta):
        v, g = _neg_logpost_vg(
            jnp.asarray(theta, jnp.float64), data, base, unknown, log_area, layout=model.layout, prior=model.prior
        )
        return float(v), np.asarray(g, float)

    return fun


def _bounds(model: RSSModel):
    area_lo = np.asarray(model.data.lower, float)[model.unknown]
    area_hi = np.asarray(model.data.upper, float)[model.unknown]
    b = [(lo, hi) for lo, hi in zip(area_lo.reshape(-1), area_hi.reshape(-1))]
    b.append(tuple(model.prior.p0))
    b += [(-30.0, 30.0)] * (model.layout.size - 1)  # logits and gains: far beyond any plausible value
    return b


def fit_map(model: RSSModel, x0, channel0: dict, max_iter: int = 3000) -> MapResult:
    """The posterior mode from positions x0 (N, 2) (or a list of such starts: the best mode found is kept) and
    channel values channel0 (p0, n, sigma[, rho, nu])."""
    starts = [x0] if np.ndim(x0) == 2 else list(x0)
    with jax.enable_x64(True):
        fun = _value_and_grad(model)
        z0 = rss.channel_to_z(channel0, model.layout, model.prior)
        bounds = _bounds(model)
        lo, hi = np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds])
        options = {"maxiter": max_iter, "maxfun": 2 * max_iter}
        best = None
        for x in starts:
            x = np.asarray(x, float)[model.unknown].reshape(-1)
            t0 = np.clip(np.concatenate([x, z0]), lo + 1e-9, hi - 1e-9)
            res = scipy.optimize.minimize(fun, t0, jac=True, method="L-BFGS-B", bounds=bounds, options=options)
            if best is None or res.fun < best.fun:
                best = res
        theta = np.asarray(best.x, float)
        cov, log_ev = laplace(fun, theta)
        pos = np.asarray(free_to_position(model, jnp.asarray(theta)[:, None]))[..., 0]
    x, z = pos[: model.layout.n_nodes], theta[2 * len(model.unknown) :]
    return MapResult(theta, x, z, float(-best.fun), cov, log_ev, bool(best.success), int(best.nit))


def hessian_fd(fun, theta, h: float = 1e-5) -> np.ndarray:
    """The Hessian of ``fun``'s value by central differences of its exact gradient (``fun(theta) -> (value,
    gradient)``, float64): 2k gradient calls of an already compiled function instead of compiling a Hessian
    (which took 1.6-4 s per variant on Utah44, more than the whole fit), symmetrised."""
    k = len(theta)
    H = np.empty((k, k))
    for j in range(k):
        e = np.zeros(k)
        e[j] = h * max(1.0, abs(theta[j]))
        H[:, j] = (fun(theta + e)[1] - fun(theta - e)[1]) / (2 * e[j])
    return 0.5 * (H + H.T)


def laplace(fun, theta):
    """(covariance, log evidence) of the Laplace approximation at theta for ``fun(theta) -> (-log posterior,
    gradient)``; a Hessian that is not positive definite (a mode on a bound) has its eigenvalues floored at 1e-8
    of the largest."""
    theta = np.asarray(theta, float)
    H = hessian_fd(fun, theta)
    w, V = np.linalg.eigh(H)
    w = np.maximum(w, 1e-8 * max(float(w.max()), 1e-12))
    cov = (V / w) @ V.T
    k = len(theta)
    log_ev = -fun(theta)[0] + 0.5 * k * math.log(2 * math.pi) - 0.5 * float(np.sum(np.log(w)))
    return cov, log_ev
