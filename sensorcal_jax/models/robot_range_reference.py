"""Plain NumPy / SciPy reference of :func:`sensorcal_jax.models.robot_range.logdensity` (loops, scipy.stats).

Written from the model's definition, not from the fast code: poses by a loop of SE(2) compositions, the
sightings' positions, the ranges, the AR(1) innovations one sighting at a time, each density from
``scipy.stats`` (normal, Student-t, the offsets' multivariate normal, the slip mixture's two normals).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats
from scipy.special import logsumexp

from .robot_range import RangePrior, RangeVariant

__all__ = ["logdensity_reference"]


def _log_uniform(x, bounds):
    lo, hi = math.log(bounds[0]), math.log(bounds[1])
    return -math.log(hi - lo) if lo <= x <= hi else -math.inf


def logdensity_reference(theta, data, variant: RangeVariant, prior: RangePrior | None = None) -> float:
    """One state's log posterior (float64) on a ``RangeData`` (its arrays read as NumPy)."""
    prior = prior or RangePrior()
    a = {k: np.asarray(getattr(data, k), float) for k in ("D", "G", "L", "slip_q", "delta", "g", "r", "gap")}
    kf, beacon, prev = (np.asarray(getattr(data, k), int) for k in ("kf", "beacon", "prev"))
    T, n = data.n_steps, data.n_beacons
    th = np.asarray(theta, float)
    w = th[: 3 * T].reshape(T, 3)
    m = th[3 * T : 3 * T + 2 * n].reshape(n, 2)
    b = th[3 * T + 2 * n : 3 * T + 3 * n]
    log_sigma, log_scale, beta, kappa, log_tau = th[-5:]
    s = math.exp(log_scale)
    out = 0.0
    for k in range(T):  # odometry: w_k ~ N(0, s^2 I) or the slip mixture
        g = stats.multivariate_normal(np.zeros(3), s**2 * np.eye(3)).logpdf(w[k])
        if variant.odometry == "slip":
            k2 = prior.slip_scale**2
            slip = stats.multivariate_normal(np.zeros(3), k2 * s**2 * np.eye(3)).logpdf(w[k])
            g = logsumexp([math.log1p(-a["slip_q"][k]) + g, math.log(a["slip_q"][k]) + slip])
        out += g
    bias = beta if variant.bias else 0.0
    poses = [np.zeros(3)]
    for k in range(T):
        step = a["D"][k] + bias * a["G"][k] + a["L"][k] @ w[k]
        x, y, h = poses[-1]
        c, sn = math.cos(h), math.sin(h)
        poses.append(np.array([x + c * step[0] - sn * step[1], y + sn * step[0] + c * step[1], h + step[2]]))
    sigma, tau = math.exp(log_sigma), math.exp(log_tau)
    e = np.zeros(len(beacon))
    for i in range(len(beacon)):
        x, y, h = poses[kf[i]]
        d = a["delta"][i] + bias * a["g"][i]
        q = np.array([x + math.cos(h) * d[0] - math.sin(h) * d[1], y + math.sin(h) * d[0] + math.cos(h) * d[1]])
        dist = math.hypot(*(m[beacon[i]] - q))
        pred = dist * (1 + 0.01 * kappa if variant.scale else 1.0) + (b[beacon[i]] if variant.offsets else 0.0)
        e[i] = a["r"][i] - pred
    for i in range(len(beacon)):
        rho = math.exp(-a["gap"][i] / tau) if variant.correlated else 0.0
        sd = sigma * math.sqrt(max(1.0 - rho * rho, 1e-12))
        u = e[i] - rho * e[prev[i]]
        if variant.noise == "gaussian":
            out += stats.norm(0.0, sd).logpdf(u)
        else:
            out += stats.t(prior.nu, 0.0, sd).logpdf(u)
    C = prior.offset_spread**2 * np.eye(n) + prior.offset_sd**2 * np.ones((n, n))
    out += stats.multivariate_normal(np.zeros(n), C).logpdf(b)
    rows = float(np.asarray(data.rows))  # beta is stored as the drift over the log, kappa in per cent
    out += stats.norm(0.0, prior.bias_sd * rows).logpdf(beta) + stats.norm(0.0, prior.scale_sd / 0.01).logpdf(kappa)
    out += _log_uniform(log_sigma, prior.sigma)
    return out + _log_uniform(log_tau, prior.tau)
