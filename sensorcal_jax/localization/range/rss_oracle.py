"""Where does the RSS model fail on a real network?  Checks that use the truth (they diagnose, they fit nothing).

* :func:`angular_correlation`: the shadowing residuals at the true positions (least-squares channel, the two
  directions and repeats of a pair averaged), each node's mean residual removed (what per-radio gains absorb);
  the correlation of the residuals of two links from one node, binned by the angle between them.  Every
  variant of ``models.rss`` makes two links' shadowing independent given the gains, so a correlation that
  falls with the angle is *spatially correlated shadowing* (walls and furniture shared by nearby links,
  Agrawal & Patwari 2009), which no variant represents: the positions then move to explain it.
* :func:`truth_vs_mode`: the log posterior at the posterior mode against its value with the nodes held at the
  truth (channel refitted there): were the model right, twice the difference would be about chi-square with
  2U degrees of freedom (U unknown nodes) -- mean 2U, sd 2 sqrt(U).
"""

from __future__ import annotations

import numpy as np

from ...models import rss
from .rss_localize import _all_anchors, _channel0
from .rss_map import build_model, fit_map
from .rss_peers import fit_channel

__all__ = ["pair_residuals", "angular_correlation", "truth_vs_mode"]

ANGLE_BINS = (0.0, 15.0, 30.0, 60.0, 90.0, 180.0)


def pair_residuals(problem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, r): every undirected pair's mean residual at the true positions under the least-squares channel."""
    t = np.asarray(problem.truth, float)
    ch = fit_channel(problem.tx, problem.rx, problem.rss_db, t)
    d = np.linalg.norm(t[problem.tx] - t[problem.rx], axis=1)
    e = problem.rss_db - (ch["p0"] - 10 * ch["n"] * np.log10(d))
    a, b = np.minimum(problem.tx, problem.rx), np.maximum(problem.tx, problem.rx)
    key = a * problem.n_nodes + b
    uniq, inv = np.unique(key, return_inverse=True)
    r = np.bincount(inv, weights=e) / np.bincount(inv)
    return uniq // problem.n_nodes, uniq % problem.n_nodes, r


def angular_correlation(problem, bins=ANGLE_BINS) -> list[dict]:
    """Per angle bin: the correlation of two links' residuals from one node (node means removed), its count of
    link pairs and a standard error (1 / sqrt(pairs), a lower bound: the pairs are not independent)."""
    t = np.asarray(problem.truth, float)
    i, j, r = pair_residuals(problem)
    n = problem.n_nodes
    R = np.full((n, n), np.nan)
    R[i, j] = R[j, i] = r
    R = R - np.nanmean(R, axis=1, keepdims=True)  # each node's mean residual: what its gains would take
    var = np.nanmean(R**2)
    prods, angles = [], []
    for c in range(n):
        nb = np.flatnonzero(np.isfinite(R[c]))
        v = t[nb] - t[c]
        ang = np.arctan2(v[:, 1], v[:, 0])
        for a in range(len(nb)):
            for b in range(a + 1, len(nb)):
                dth = abs((ang[a] - ang[b] + np.pi) % (2 * np.pi) - np.pi)
                angles.append(np.degrees(dth))
                prods.append(R[c, nb[a]] * R[c, nb[b]])
    prods, angles = np.asarray(prods), np.asarray(angles)
    out = []
    for lo, hi in zip(bins[:-1], bins[1:]):
        sel = (angles >= lo) & (angles < hi)
        k = int(sel.sum())
        out.append(
            {
                "angle_deg": [lo, hi],
                "correlation": float(prods[sel].mean() / var) if k else None,
                "pairs": k,
                "se": float(1 / np.sqrt(k)) if k else None,
            }
        )
    return out


def truth_vs_mode(problem, variant: rss.RSSVariant, mode_positions, prior=None) -> dict:
    """The variant's log posterior at its mode (searched from ``mode_positions``: positions or a list of starts,
    none of them the truth) and with every node at the truth."""
    prior = prior or rss.RSSPrior()
    ols = fit_channel(problem.tx, problem.rx, problem.rss_db, problem.truth)
    ch0 = _channel0(ols)
    m = build_model(problem, variant, prior)
    at_mode = fit_map(m, mode_positions, ch0)
    m_truth = build_model(_all_anchors(problem), variant, prior)
    at_truth = fit_map(m_truth, problem.truth, ch0)
    # the same posterior at the truth: the channel's log posterior with the unknown nodes' box prior added back
    lp_truth = at_truth.logpost - m.log_box_area + m_truth.log_box_area
    U = len(m.unknown)
    diff = 2 * (at_mode.logpost - lp_truth)
    return {
        "variant": variant.name,
        "log_posterior_mode": at_mode.logpost,
        "log_posterior_truth": lp_truth,
        "twice_difference": diff,
        "chi2_dof": 2 * U,
        "chi2_mean": 2 * U,
        "chi2_sd": float(2 * np.sqrt(U)),
        "z": float((diff - 2 * U) / (2 * np.sqrt(U))),
    }
