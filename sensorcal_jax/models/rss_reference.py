"""The plain NumPy / SciPy reference of :mod:`sensorcal_jax.models.rss`: every group's readings evaluated as
one vector with scipy's multivariate normal or t, the covariance (1 - rho) sigma^2 I + rho sigma^2 J built
explicitly.  No statistics, no JAX: what the fast density is compared with on random inputs."""

from __future__ import annotations

import math

import numpy as np
import scipy.stats

from .rss import RSSVariant

__all__ = ["reference_loglik", "reference_logprior"]


def reference_loglik(x, ch: dict, tx, rx, rss_db, variant: RSSVariant) -> float:
    """log p(readings | positions x (N, 2), channel values ch) for one chain: ch has floats p0, n, sigma, rho,
    nu and arrays t, r (N,)."""
    x, y = np.asarray(x, float), np.asarray(rss_db, float)
    tx, rx = np.asarray(tx), np.asarray(rx)
    key = [(min(i, j), max(i, j)) if variant.shared else (i, j) for i, j in zip(tx.tolist(), rx.tolist())]
    groups: dict = {}
    for k, g in enumerate(key):
        groups.setdefault(g, []).append(k)
    t, r = np.asarray(ch["t"], float), np.asarray(ch["r"], float)
    s2, rho = float(ch["sigma"]) ** 2, float(ch["rho"])
    total = 0.0
    for members in groups.values():
        idx = np.asarray(members)
        i, j = tx[idx], rx[idx]
        d = np.sqrt(np.sum((x[i] - x[j]) ** 2, axis=1) + 1e-6)
        mu = ch["p0"] + t[i] + r[j] - 10.0 * ch["n"] * np.log10(d)
        m = len(idx)
        cov = (1.0 - rho) * s2 * np.eye(m) + rho * s2 * np.ones((m, m))
        if variant.tails == "student":
            total += float(scipy.stats.multivariate_t(mu, cov, df=float(ch["nu"])).logpdf(y[idx]))
        else:
            total += float(scipy.stats.multivariate_normal(mu, cov).logpdf(y[idx]))
    return total


def reference_logprior(ch: dict, prior, variant: RSSVariant, rho_active: bool) -> float:
    """log prior density of the channel in the sampler's unconstrained coordinates (uniform boxes through their
    logistic maps, nu log-uniform, P0 flat, gains Gaussian), from the parameter values."""

    def logit_density(v, lo, hi):  # density of u = logit((v - lo) / (hi - lo)) for v uniform on [lo, hi]
        p = (v - lo) / (hi - lo)
        return math.log(p) + math.log1p(-p)

    lp = -math.log(prior.p0[1] - prior.p0[0]) if prior.p0[0] <= ch["p0"] <= prior.p0[1] else -math.inf
    lp += logit_density(ch["n"], *prior.n) + logit_density(ch["sigma"], *prior.sigma)
    if rho_active:
        lp += logit_density(ch["rho"], *prior.rho)
    if variant.tails == "student":
        lp += logit_density(math.log(ch["nu"]), math.log(prior.nu[0]), math.log(prior.nu[1]))
    if variant.gains:
        g = np.concatenate([ch["t"], ch["r"]])
        lp += float(np.sum(scipy.stats.norm(0, prior.gain_sd).logpdf(g)))
    return lp
