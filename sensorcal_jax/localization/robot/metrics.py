"""Scores for Ch.7 sensor-map estimates: the generalized Hausdorff distance between sample clouds
(Table 7.2), rigid alignment to a ground truth in another frame, and credible-ellipse coverage.

A *sample* is a whole sensor map: a cloud is ``(S, n, 2)`` (or ``(S, n, 3)``) or already flat
``(S, D)``; clouds are flattened to ``(S, D)`` before any distance is taken, so ``||a - b||`` is
the L2 norm over every coordinate of every sensor (thesis §5.2: 3 sensors x 2 = 6-D).

NumPy / SciPy only; nearest neighbours through :class:`scipy.spatial.cKDTree` (no Python loop
over samples).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import chi2

__all__ = [
    "flatten_cloud",
    "hausdorff_quantile",
    "within_cloud_calibration",
    "hausdorff_score",
    "rigid_align",
    "apply_rigid",
    "aligned_rmse",
    "mahalanobis2",
    "ellipse_inside",
    "ellipse_coverage",
    "sample_ellipse_coverage",
    "squared_error",
    "cloud_gaussian",
    "gaussian_draws",
]


def flatten_cloud(cloud, name: str = "cloud") -> np.ndarray:
    """(S, ...) samples -> (S, D) float array; ValueError naming ``name`` on bad shape or values."""
    a = np.asarray(cloud, float)
    if a.ndim < 2:
        raise ValueError(f"{name} must have shape (S, D) or (S, n, k), got {a.shape}")
    a = a.reshape(a.shape[0], -1)
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"{name} is empty: shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: non-finite value at sample {int(np.argwhere(~np.isfinite(a))[0, 0])}")
    return a


def _check_q(q):
    if not (isinstance(q, (int, float, np.floating)) and 0.0 <= float(q) <= 1.0):
        raise ValueError(f"q must be a quantile level in [0, 1], got {q!r}")
    return float(q)


def hausdorff_quantile(A, B, q: float = 0.95, symmetric: bool = False) -> float:
    """Generalized Hausdorff distance ``D_h = q-th quantile over a in A of min over b in B of ||a - b||``.

    This is the *directed* distance as the thesis writes it (``k th sup_{a in A} inf_{b in B}``,
    k the 95th quantile): it measures how far the samples of ``A`` lie from the cloud ``B`` and is
    not symmetric.  ``q = 1`` is the classical directed Hausdorff distance.  The quantile is NumPy's
    default (linear interpolation between order statistics).  ``symmetric=True`` returns
    ``max(D_h(A, B), D_h(B, A))``.

    A, B: (N_A, ...), (N_B, ...) sample clouds of one dimension D after flattening.
    """
    q = _check_q(q)
    a, b = flatten_cloud(A, "A"), flatten_cloud(B, "B")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"A and B must have one sample dimension, got {a.shape[1]} and {b.shape[1]}")
    d = float(np.quantile(cKDTree(b).query(a, k=1)[0], q))
    if symmetric:
        d = max(d, float(np.quantile(cKDTree(a).query(b, k=1)[0], q)))
    return d


def _subsets(cloud, M, N, rng, name):
    if not (isinstance(M, (int, np.integer)) and M >= 2):
        raise ValueError(f"M must be an integer >= 2, got {M!r}")
    if not (isinstance(N, (int, np.integer)) and N >= 1):
        raise ValueError(f"N must be a positive integer, got {N!r}")
    if cloud.shape[0] < M * N:
        raise ValueError(f"{name} has {cloud.shape[0]} samples, fewer than M * N = {M} * {N} = {M * N}")
    idx = rng.permutation(cloud.shape[0])[: M * N].reshape(M, N)
    return [cloud[i] for i in idx]


def within_cloud_calibration(control, M: int = 5, N: int = 480, q: float = 0.95, seed=0):
    """The control cloud's own spread of ``D_h`` (Table 7.2's "within-cloud" row).

    The control cloud is split into ``M`` disjoint random subsets ``S_0..S_{M-1}`` of ``N`` samples
    (a random permutation drawn from ``seed``; ValueError if it has fewer than ``M * N``), and
    ``D_h(S_i, S_j)`` (directed, :func:`hausdorff_quantile`) is taken once for every unordered pair
    ``i < j``: ``M (M - 1) / 2`` values, the thesis' "10 comparisons" for ``M = 5``.
    Returns ``(mu, sigma, values)``: their mean, their sample sd (``ddof = 1``) and the values.
    """
    c = flatten_cloud(control, "control")
    sets = _subsets(c, M, N, np.random.default_rng(seed), "control")
    values = np.array([hausdorff_quantile(sets[i], sets[j], q) for i in range(M) for j in range(i + 1, M)])
    return float(values.mean()), float(values.std(ddof=1)), values


def hausdorff_score(control, other, M: int = 5, N: int = 480, q: float = 0.95, seed=0) -> dict:
    """How many within-cloud standard deviations a comparison cloud is from the control (Table 7.2).

    ``mu, sigma`` come from :func:`within_cloud_calibration` (same ``M, N, q, seed``).  The distance
    is one pair of size-``N`` sets, as each calibration value is: ``d = D_h(O, S_0)`` with ``O`` a
    random size-``N`` subset of ``other`` and ``S_0`` the first control subset of the calibration
    partition.  The direction matches the calibration's ``D_h(S_i, S_j)``: the comparison set plays
    ``S_i`` (how far its samples lie from the control).  ``z = |d - mu| / sigma`` (the absolute
    value also flags a comparison cloud that is too *concentrated*, whose ``d`` falls below ``mu``).

    Returns dict(distance=d, mu=mu, sigma=sigma, z=z, values=calibration values).
    """
    c = flatten_cloud(control, "control")
    o = flatten_cloud(other, "other")
    if o.shape[1] != c.shape[1]:
        raise ValueError(f"other must have the control's sample dimension {c.shape[1]}, got {o.shape[1]}")
    if o.shape[0] < N:
        raise ValueError(f"other has {o.shape[0]} samples, fewer than N = {N}")
    rng = np.random.default_rng(seed)
    sets = _subsets(c, M, N, rng, "control")
    values = np.array([hausdorff_quantile(sets[i], sets[j], q) for i in range(M) for j in range(i + 1, M)])
    mu, sigma = float(values.mean()), float(values.std(ddof=1))
    subset = o[rng.permutation(o.shape[0])[:N]]
    d = hausdorff_quantile(subset, sets[0], q)
    z = abs(d - mu) / sigma if sigma > 0 else (0.0 if d == mu else float("inf"))
    return {"distance": d, "mu": mu, "sigma": sigma, "z": float(z), "values": values}


def _points(a, name, dim=None):
    a = np.asarray(a, float)
    if a.ndim != 2 or (dim is not None and a.shape[1] != dim):
        raise ValueError(f"{name} must have shape (n, {dim or 'D'}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: non-finite value at row {int(np.argwhere(~np.isfinite(a))[0, 0])}")
    return a


def rigid_align(estimate, truth, weights=None):
    """Best rotation + translation (no scale, no reflection) taking ``estimate`` onto ``truth``.

    Minimizes ``sum_i w_i ||R e_i + t - g_i||^2`` over proper rotations ``R`` (det +1) and ``t``
    (Kabsch / Umeyama without scale; the sign correction keeps ``det R = +1`` even when a reflection
    fits better).  estimate, truth: (n, D) with n >= 2; weights (n,) >= 0, not all zero.
    Returns ``(R, t)``: (D, D), (D,).  Apply with :func:`apply_rigid`.
    """
    e = _points(estimate, "estimate")
    g = _points(truth, "truth", e.shape[1])
    if g.shape[0] != e.shape[0] or e.shape[0] < 2:
        raise ValueError(f"estimate and truth must hold the same n >= 2 points, got {e.shape[0]} and {g.shape[0]}")
    w = np.ones(e.shape[0]) if weights is None else np.asarray(weights, float)
    if w.shape != (e.shape[0],) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError(f"weights must be ({e.shape[0]},) finite, >= 0 and not all zero")
    w = w / w.sum()
    ce, cg = w @ e, w @ g
    H = (e - ce).T @ ((g - cg) * w[:, None])  # sum_i w_i (e_i - ce)(g_i - cg)^T
    U, _, Vt = np.linalg.svd(H)
    D = np.eye(e.shape[1])
    D[-1, -1] = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ D @ U.T
    return R, cg - R @ ce


def apply_rigid(points, R, t) -> np.ndarray:
    """``R p + t`` for points of any leading shape (..., D): one transform for every sample of a cloud."""
    p = np.asarray(points, float)
    R, t = np.asarray(R, float), np.asarray(t, float)
    if R.ndim != 2 or R.shape[0] != R.shape[1] or t.shape != (R.shape[0],) or p.shape[-1] != R.shape[0]:
        raise ValueError(f"need points (..., D), R (D, D), t (D,); got {p.shape}, {R.shape}, {t.shape}")
    return p @ R.T + t


def aligned_rmse(estimate, truth, weights=None) -> float:
    """Root mean square sensor position error after :func:`rigid_align` (per sensor Euclidean error)."""
    R, t = rigid_align(estimate, truth, weights)
    r = apply_rigid(estimate, R, t) - np.asarray(truth, float)
    return float(np.sqrt(np.mean(np.sum(r * r, axis=1))))


def mahalanobis2(mean, cov, x) -> np.ndarray:
    """Squared Mahalanobis distance per sensor: mean (n, k), cov (n, k, k), x (n, k) -> (n,)."""
    m = _points(mean, "mean")
    x = _points(x, "truth", m.shape[1])
    C = np.asarray(cov, float)
    if C.shape != (m.shape[0], m.shape[1], m.shape[1]) or x.shape[0] != m.shape[0]:
        raise ValueError(f"need mean (n, k), cov (n, k, k), truth (n, k); got {m.shape}, {C.shape}, {x.shape}")
    d = x - m
    return np.einsum("ni,ni->n", d, np.linalg.solve(C, d[..., None])[..., 0])


def ellipse_inside(mean, cov, truth, level: float = 0.95) -> np.ndarray:
    """(n,) bool: the truth lies inside the sensor's ``level`` credible ellipse of the Gaussian
    ``N(mean, cov)``, i.e. ``Mahalanobis^2 < chi2.ppf(level, k)`` (k = 2 for positions)."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    m2 = mahalanobis2(mean, cov, truth)
    return m2 < chi2.ppf(level, np.asarray(mean).shape[1])


def ellipse_coverage(mean, cov, truth, level: float = 0.95) -> float:
    """Fraction of sensors whose truth lies inside their ``level`` ellipse, from a Gaussian per sensor
    (mean (n, 2), cov (n, 2, 2): an EKF's or GTSAM's marginals)."""
    return float(np.mean(ellipse_inside(mean, cov, truth, level)))


def sample_ellipse_coverage(samples, truth, level: float = 0.95) -> float:
    """:func:`ellipse_coverage` from a sample cloud (S, n, 2): each sensor's ellipse is the Gaussian
    with the samples' mean and covariance (``ddof = 1``) for that sensor."""
    s = np.asarray(samples, float)
    if s.ndim != 3 or s.shape[0] < s.shape[2] + 1:
        raise ValueError(f"samples must have shape (S, n, k) with S > k, got {s.shape}")
    mean = s.mean(axis=0)
    d = s - mean
    cov = np.einsum("sni,snj->nij", d, d) / (s.shape[0] - 1)
    return ellipse_coverage(mean, cov, truth, level)


def squared_error(estimate, truth):
    """Per-sensor squared position error (n,) and its total: estimate, truth (n, k) in one frame."""
    e = _points(estimate, "estimate")
    g = _points(truth, "truth", e.shape[1])
    if g.shape[0] != e.shape[0]:
        raise ValueError(f"estimate and truth must hold the same n points, got {e.shape[0]} and {g.shape[0]}")
    per = np.sum((e - g) ** 2, axis=1)
    return per, float(per.sum())


def cloud_gaussian(samples):
    """Mean (n, k) and per-sensor covariance (n, k, k) of a sample cloud (S, n, k) (unbiased, ddof 1)."""
    x = np.asarray(samples, float)
    m = x.mean(0)
    d = x - m
    return m, np.einsum("snc,snd->ncd", d, d) / max(x.shape[0] - 1, 1)


def gaussian_draws(mean, cov, eps):
    """Draws ``mean + L eps`` (..., k) from Gaussians (mean (..., k), cov (..., k, k)) given standard normals eps
    (..., k), L the lower Cholesky factor of each cov (float64)."""
    return mean + np.einsum("...ij,...j->...i", np.linalg.cholesky(np.asarray(cov, float)), eps)
