"""The mode, Laplace approximation and evidence of a range-only robot log (:mod:`sensorcal_jax.models.robot_range`).

* **Starts from nothing** (:func:`starts`): the dead-reckoned path (``w = 0``), each beacon multilaterated
  from it (linear least squares on ``r^2 = |m|^2 - 2 m.q + |q|^2``, offset 0), the range noise scale from
  those residuals; then ``n_starts - 1`` over-dispersed copies: every beacon reflected across the principal
  axis of its sighting positions with probability 1/2 (the ring's mirror mode when the path is nearly
  straight) and moved by ``jitter`` times the spread of those positions.
* :func:`fit_map`: float64 L-BFGS-B (SciPy) on the JAX log posterior, bounded where the priors are.
* :func:`laplace`: the Hessian by ``jax.hessian`` (float64), its inverse, and the Laplace evidence
  ``log p* + d/2 log 2 pi - 1/2 log det H`` (the beacons' flat prior omitted: a constant shared by every
  variant, so differences between variants are log Bayes factors).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

from ...models import robot_range as rr

__all__ = ["MapFit", "starts", "profile_bias", "fit_map", "laplace", "best_fit", "multilaterate"]


class MapFit(NamedTuple):
    theta: np.ndarray  # (dim,) float64
    logpost: float
    converged: bool
    n_iter: int
    start: int  # which start it came from


def multilaterate(q, r, beacon, n: int, offset=None) -> np.ndarray:
    """(n, 2) beacon positions by linear least squares from sighting positions q (K, 2) and ranges r (K,)."""
    out = np.zeros((n, 2))
    for j in range(n):
        k = beacon == j
        rr_ = r[k] - (0.0 if offset is None else offset[j])
        A = np.c_[2.0 * q[k], -np.ones(k.sum())]
        y = np.sum(q[k] ** 2, 1) - np.maximum(rr_, 0.0) ** 2
        if k.sum() >= 3 and np.linalg.matrix_rank(A) == 3:
            out[j] = np.linalg.lstsq(A, y, rcond=None)[0][:2]
        else:  # too few sightings for a fix: the mean sighting position
            out[j] = q[k].mean(0)
    return out


def _principal_flip(m, q):
    """m reflected across the principal axis through the centroid of the points q (K, 2)."""
    c = q.mean(0)
    _, _, vt = np.linalg.svd(q - c, full_matrices=False)
    a = vt[0]
    v = m - c
    return c + 2.0 * (v @ a) * a - v


def _dead_reckoned(data, bias):
    """Sighting positions (K, 2) of the dead-reckoned path (w = 0) with heading bias ``bias``."""
    z, b = jnp.zeros((data.n_steps, 3)), jnp.asarray(bias, data.D.dtype)
    return np.asarray(rr.sighting_positions(rr.keyframe_poses(z, b, data), b, data), float)


def _fix(data, bias):
    """Beacons multilaterated from the dead-reckoned path, and the residuals' robust spread."""
    q = _dead_reckoned(data, bias)
    r, bj = np.asarray(data.r, float), np.asarray(data.beacon)
    m = multilaterate(q, r, bj, data.n_beacons)
    res = r - np.linalg.norm(m[bj] - q, axis=1)
    return m, q, float(1.4826 * np.median(np.abs(res - np.median(res))))


def profile_bias(data, prior: rr.RangePrior, n_grid: int = 121, refine: int = 3) -> float:
    """The heading bias whose dead-reckoned path lets the beacons be multilaterated best (the smallest robust
    spread of the range residuals): a grid over +-3 prior sd, refined ``refine`` times around its best point."""
    lo, hi = (x * prior.bias_sd * float(data.rows) for x in (-3.0, 3.0))  # the drift over the log (rad)
    best = 0.0
    for _ in range(refine + 1):
        grid = np.linspace(lo, hi, n_grid)
        spread = [_fix(data, g)[2] for g in grid]
        best = float(grid[int(np.argmin(spread))])
        step = grid[1] - grid[0]
        lo, hi = best - 2 * step, best + 2 * step
    return best


def starts(data: rr.RangeData, n_starts: int, rng, prior: rr.RangePrior | None = None, jitter: float = 0.5):
    """(n_starts, dim) float64 starts from nothing (see the module docstring): the dead-reckoned path with the
    profiled heading bias (0 for a variant without one is the caller's choice), beacons multilaterated from it."""
    prior = prior or rr.RangePrior()
    bias = profile_bias(data, prior)
    m, q, spread = _fix(data, bias)
    bj = np.asarray(data.beacon)
    th0 = np.zeros(data.dim)
    T, n = data.n_steps, data.n_beacons
    th0[3 * T : 3 * T + 2 * n] = m.reshape(-1)
    th0[rr.LOG_SIGMA] = math.log(float(np.clip(spread, 0.05, 10.0)))
    th0[rr.BIAS] = bias
    th0[rr.LOG_TAU] = math.log(math.sqrt(prior.tau[0] * prior.tau[1]))
    out = [th0]
    for _ in range(n_starts - 1):
        t = th0.copy()
        mm = m.copy()
        for j in range(n):
            qj = q[bj == j]
            if len(qj) >= 2 and rng.random() < 0.5:
                mm[j] = _principal_flip(mm[j], qj)
            mm[j] += jitter * qj.std(0).mean() * rng.standard_normal(2)
        t[3 * T : 3 * T + 2 * n] = mm.reshape(-1)
        out.append(t)
    return np.asarray(out)


@functools.lru_cache(maxsize=32)
def _value_and_grad(variant: rr.RangeVariant, prior: rr.RangePrior):
    return jax.jit(jax.value_and_grad(lambda th, data: -rr.logdensity(th, data, variant, prior)))


@functools.lru_cache(maxsize=32)
def _hessian(variant: rr.RangeVariant, prior: rr.RangePrior):
    return jax.jit(jax.hessian(lambda th, data: -rr.logdensity(th, data, variant, prior)))


def _f64(data):
    return jax.tree_util.tree_map(lambda a: a.astype(jnp.float64) if jnp.issubdtype(a.dtype, jnp.floating) else a, data)


def _bounds(data, prior):
    b = [(None, None)] * data.dim
    for i, bounds in ((rr.LOG_SIGMA, prior.sigma), (rr.LOG_TAU, prior.tau)):
        b[i] = tuple(math.log(x) for x in bounds)
    return b


def _residuals(variant, prior):
    """``res(theta, data)``: residuals whose half sum of squares is -log posterior up to terms constant in every
    coordinate but log sigma and log s (held at theta's values): the Gauss-Newton stage's objective (slip-aware
    odometry enters it as Gaussian)."""

    def res(theta, data):
        w, _, b, log_sigma, log_scale, bias, kappa, _ = rr.unpack(theta, data)
        e, _ = rr.innovations(theta, data, variant)
        if variant.noise == "student":
            nu = prior.nu
            e = jnp.sign(e) * jnp.sqrt((nu + 1.0) * jnp.log1p(e * e / nu))
        U = jnp.asarray(rr.offset_precision_root(data.n_beacons, prior), theta.dtype)
        globs = jnp.stack([bias / (prior.bias_sd * data.rows), kappa * rr.KAPPA_UNIT / prior.scale_sd])
        return jnp.concatenate([w.reshape(-1) * jnp.exp(-log_scale), e, U @ b, globs])

    return res


@functools.lru_cache(maxsize=32)
def _gn_fns(variant, prior):
    res = _residuals(variant, prior)
    return jax.jit(res), jax.jit(jax.jacfwd(res))


def _gauss_newton(data, variant, prior, theta, outer: int = 3, max_nfev: int = 50):
    """Trust-region least squares (SciPy) on every coordinate but the two scales, alternated with the scales' own
    optima given the rest (1-D, exact)."""
    res, jac = _gn_fns(variant, prior)
    d64 = _f64(data)
    t = np.asarray(theta, float).copy()
    free = rr.active(variant, data)
    fixed = [rr.LOG_SIGMA, rr.LOG_TAU]
    free[fixed] = False

    def full(x):
        out = t.copy()
        out[free] = x
        return out

    vg = _value_and_grad(variant, prior)
    for _ in range(outer):

        def f(x):
            return np.asarray(res(jnp.asarray(full(x)), d64), float)

        def J(x):
            return np.asarray(jac(jnp.asarray(full(x)), d64), float)[:, free]

        sol = scipy.optimize.least_squares(
            f, t[free], jac=J, method="trf", x_scale="jac", tr_solver="lsmr", max_nfev=max_nfev
        )
        t[free] = sol.x
        for i in (
            fixed if variant.correlated else fixed[:1]
        ):  # each scale given the rest: a bounded 1-D minimisation of the exact density
            lo, hi = _bounds(data, prior)[i]

            def g(v, i=i):
                tt = t.copy()
                tt[i] = v
                return float(vg(jnp.asarray(tt), d64)[0])

            t[i] = scipy.optimize.minimize_scalar(g, bounds=(lo, hi), method="bounded").x
    return t


def fit_map(data, variant, prior, theta0, max_iter: int = 5000, start: int = 0) -> MapFit:
    """The mode from ``theta0``: the Gauss-Newton stage, then float64 L-BFGS-B on the exact log posterior."""
    with jax.enable_x64(True):
        d64 = _f64(data)
        vg = _value_and_grad(variant, prior)
        bounds = _bounds(data, prior)
        t0 = np.asarray(theta0, float).copy()
        for i in (rr.LOG_SIGMA, rr.LOG_TAU):
            t0[i] = np.clip(t0[i], *bounds[i])
        on = rr.active(variant, data)
        t0[~on] = rr.inactive_value(data, prior)[~on]
        bounds = [b if a else (v, v) for a, b, v in zip(on, bounds, t0)]  # an inactive coordinate held
        t0 = _gauss_newton(data, variant, prior, t0)

        def fun(t):
            v, g = vg(jnp.asarray(t, jnp.float64), d64)
            v = float(v)
            return (v, np.asarray(g, float)) if math.isfinite(v) else (1e300, np.zeros_like(t))

        res = scipy.optimize.minimize(
            fun,
            t0,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": max_iter, "maxfun": 2 * max_iter, "ftol": 1e-13, "gtol": 1e-6, "maxcor": 30},
        )
    return MapFit(np.asarray(res.x, float), -float(res.fun), bool(res.success), int(res.nit), start)


def best_fit(data, variant, prior, theta_starts) -> tuple[MapFit, list]:
    """The best mode over several starts, and every start's fit."""
    fits = [fit_map(data, variant, prior, t, start=i) for i, t in enumerate(theta_starts)]
    return max(fits, key=lambda f: f.logpost), fits


class Laplace(NamedTuple):
    cov: np.ndarray  # (dim, dim); zero rows and columns for the inactive coordinates
    log_evidence: float
    min_eig: float  # smallest Hessian eigenvalue (<= 0: not a strict mode)


def laplace(data, variant, prior, theta) -> Laplace:
    """The Laplace approximation at ``theta`` (float64) over the variant's active coordinates; the inactive ones
    (held at their prior's centre) integrate out exactly and add nothing to the evidence."""
    on = rr.active(variant, data)
    with jax.enable_x64(True):
        H = np.asarray(_hessian(variant, prior)(jnp.asarray(theta, jnp.float64), _f64(data)), float)
        logp = float(rr.logdensity(jnp.asarray(theta, jnp.float64), _f64(data), variant, prior))
    logp -= rr.inactive_logprior(variant, data, prior)
    H = 0.5 * (H + H.T)[np.ix_(on, on)]
    vals, vecs = np.linalg.eigh(H)
    floor = 1e-9 * max(vals.max(), 1.0)
    v = np.maximum(vals, floor)
    cov = np.zeros((len(theta), len(theta)))
    cov[np.ix_(on, on)] = (vecs / v) @ vecs.T
    ev = logp + 0.5 * int(on.sum()) * math.log(2 * math.pi) - 0.5 * float(np.sum(np.log(v)))
    return Laplace(cov, ev, float(vals.min()))
