"""Localization accuracy metrics and Cramer-Rao lower bounds (thesis Ch. 6).

Plain NumPy / SciPy, no JAX: these are evaluation utilities applied to
posterior samples after inference has finished.

Conventions
-----------
* ``samples``   : (S, N, 2) posterior samples of all node positions
  (S = particles x draws, flattened).  Beacon (anchor) samples equal their
  known positions.
* ``positions`` : (N, 2) true positions.
* ``anchors``   : int index array of the beacon nodes (a boolean mask of
  length N is accepted too).

Functions
---------
per_sensor_error(samples, positions)                -> (N,)   Eq. 6.3
variance_metric(samples)                            -> (N,)
localization_summary(samples, positions, anchors, crlb_cov=None) -> dict
fisher_information_range(d, model)                  -> I(d)
crlb(positions, anchors, measured, model)           -> dict

``model`` is a :class:`~sensorcal_jax.models.measurement.MeasurementModel`
(its kind defines I(d)).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.sparse as sps
from scipy import stats

from ...models.measurement import KINDS, MeasurementModel
from . import metrics_sparse

__all__ = [
    "CloudMoments",
    "D_MIN",
    "RANGE_MODELS",
    "per_sensor_error",
    "variance_metric",
    "coverage_mask",
    "localization_summary",
    "fisher_information_range",
    "crlb",
    "ideal_posterior_scores",
]


class CloudMoments:
    """Moments of a sample posterior held as ``self.samples`` (chains, draws, N, 2): the pooled draws, the
    per-node mean and 2 x 2 covariance (shared by ``RangePosterior`` and the read-back ``PosteriorCloud``)."""

    @property
    def n_nodes(self) -> int:
        return self.samples.shape[2]

    @property
    def flat_samples(self) -> np.ndarray:
        return self.samples.reshape(-1, self.n_nodes, 2)

    @property
    def mean(self) -> np.ndarray:
        return self.flat_samples.mean(0)

    @property
    def cov(self) -> np.ndarray:
        x = self.flat_samples - self.mean
        return np.einsum("snc,snd->ncd", x, x) / max(x.shape[0] - 1, 1)


#: distances are clamped to at least this value before evaluating I(d)
D_MIN = 1e-3

#: measurement model kinds understood by :func:`fisher_information_range`
RANGE_MODELS = KINDS

# eigenvalues of a sample covariance below this fraction of the largest one
# are treated as exactly zero (degenerate Gaussian fit)
_COV_RTOL = 1e-10


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def _as_samples(samples) -> np.ndarray:
    s = np.asarray(samples, dtype=float)
    if s.ndim == 2:  # a single sample (N, 2)
        s = s[None]
    if s.ndim != 3 or s.shape[-1] != 2:
        raise ValueError(f"samples must have shape (S, N, 2); got {s.shape}")
    if s.shape[0] < 1:
        raise ValueError("samples must contain at least one sample")
    return s


def _as_positions(positions, n: int | None = None) -> np.ndarray:
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[-1] != 2:
        raise ValueError(f"positions must have shape (N, 2); got {p.shape}")
    if n is not None and p.shape[0] != n:
        raise ValueError(f"positions has {p.shape[0]} nodes but samples have {n}")
    return p


def _unknown_mask(anchors, n: int) -> np.ndarray:
    """Boolean mask (N,) that is True for non-anchor (unknown) nodes."""
    if anchors is None:
        return np.ones(n, dtype=bool)
    a = np.asarray(anchors)
    if a.dtype == bool:
        if a.shape != (n,):
            raise ValueError(f"boolean anchor mask must have shape ({n},)")
        return ~a
    a = a.astype(int).ravel()
    if a.size and (a.min() < -n or a.max() >= n):
        raise ValueError(f"anchor index out of range for {n} nodes")
    mask = np.ones(n, dtype=bool)
    mask[a] = False
    return mask


def _f(x) -> float:
    return float(x)


# --------------------------------------------------------------------------
# sample-based error metrics
# --------------------------------------------------------------------------
def per_sensor_error(samples, positions) -> np.ndarray:
    """Eq. 6.3: ``E_i = mean_s || samples[s, i] - positions[i] ||``.

    Returns an (N,) array (anchors give 0 when their samples equal truth).
    """
    s = _as_samples(samples)
    p = _as_positions(positions, s.shape[1])
    return np.linalg.norm(s - p[None], axis=-1).mean(axis=0)


def variance_metric(samples) -> np.ndarray:
    """Thesis variance metric: ``mean_s || samples[s, i] - mean_s' samples[s', i] ||``.

    The mean Euclidean distance of each node's samples from their own mean
    position; (N,) array.
    """
    s = _as_samples(samples)
    return np.linalg.norm(s - s.mean(axis=0, keepdims=True), axis=-1).mean(axis=0)


def _sample_cov(s: np.ndarray) -> np.ndarray:
    """Unbiased (ddof=1) per-node sample covariance, (N, 2, 2); zeros if S == 1."""
    S = s.shape[0]
    if S < 2:
        return np.zeros((s.shape[1], 2, 2))
    c = s - s.mean(axis=0, keepdims=True)
    return np.einsum("sni,snj->nij", c, c) / (S - 1)


def _mahalanobis_sq(cov: np.ndarray, diff: np.ndarray):
    """Squared Mahalanobis distance that tolerates degenerate covariances.

    Directions with (numerically) zero variance are treated as exact: a
    non-zero offset along one makes the distance ``inf``.  Returns
    ``(m2, rank)`` with ``rank`` the number of non-degenerate directions
    (0 -> the ellipse is a point, 1 -> a segment, 2 -> a proper ellipse).
    Non-finite inputs give ``m2 = inf``.
    """
    n = cov.shape[0]
    finite = np.isfinite(cov).all(axis=(1, 2)) & np.isfinite(diff).all(axis=1)
    cov = np.where(finite[:, None, None], cov, 0.0)
    diff = np.where(finite[:, None], diff, 0.0)
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    w, V = np.linalg.eigh(cov)  # ascending eigenvalues, (n, 2), (n, 2, 2)
    wmax = np.max(w, axis=1)
    pos = (w > _COV_RTOL * wmax[:, None]) & (wmax[:, None] > 0)
    proj = np.einsum("nij,ni->nj", V, diff)  # coordinates in eigenbasis
    w_safe = np.where(pos, w, 1.0)
    m2 = np.sum(np.where(pos, proj**2 / w_safe, 0.0), axis=1)
    # offsets orthogonal to the support of the degenerate Gaussian
    off = np.sqrt(np.sum(np.where(pos, 0.0, proj**2), axis=1))
    scale = np.maximum.reduce([np.ones(n), np.linalg.norm(diff, axis=1), np.sqrt(np.maximum(wmax, 0.0))])
    outside = off > 1e-12 * scale
    m2 = np.where(outside | ~finite, np.inf, m2)
    rank = pos.sum(axis=1)
    return m2, rank


def coverage_mask(samples, positions, level: float = 0.9) -> np.ndarray:
    """Per-node bool: truth inside the ``level`` credible ellipse of a Gaussian
    fit (sample mean, ddof=1 sample covariance) to that node's samples.

    Covered iff Mahalanobis^2 < chi2(2).ppf(level).  A degenerate fit is
    handled as a degenerate Gaussian: rank 0 (all samples identical) is a
    point, covered only if it coincides with the truth; rank 1 is a segment
    (threshold chi2(1).ppf(level), and the truth must lie on its line).
    """
    if not 0.0 < level < 1.0:
        raise ValueError("level must be in (0, 1)")
    s = _as_samples(samples)
    p = _as_positions(positions, s.shape[1])
    m2, rank = _mahalanobis_sq(_sample_cov(s), p - s.mean(axis=0))
    thr = np.where(rank >= 2, stats.chi2.ppf(level, 2), stats.chi2.ppf(level, 1))
    return np.where(rank == 0, m2 == 0.0, m2 < thr)


def _crlb_blocks(crlb_cov, unknown: np.ndarray) -> np.ndarray:
    """Bring ``crlb_cov`` (dict from :func:`crlb`, (N,2,2) or (n_unknown,2,2))
    to the (n_unknown, 2, 2) blocks of the unknown nodes."""
    if isinstance(crlb_cov, Mapping):
        if "cov" not in crlb_cov:
            raise ValueError("crlb_cov dict must have a 'cov' entry")
        crlb_cov = crlb_cov["cov"]
    c = np.asarray(crlb_cov, dtype=float)
    n, nu = unknown.size, int(unknown.sum())
    if c.ndim != 3 or c.shape[1:] != (2, 2):
        raise ValueError(f"crlb_cov must have shape (N_unknown, 2, 2); got {c.shape}")
    if c.shape[0] == n:
        return c[unknown]
    if c.shape[0] == nu:
        return c
    raise ValueError(f"crlb_cov has {c.shape[0]} blocks; expected {nu} (unknown) or {n} (all)")


def localization_summary(samples, positions, anchors, crlb_cov=None) -> dict:
    """Summary of a localization posterior against the truth.

    All statistics except ``per_sensor_error`` are over non-anchor nodes.

    Keys: ``mean_error``, ``worst_error`` (mean / max of Eq. 6.3 E_i),
    ``per_sensor_error`` (list, all N nodes), ``rmse`` (sqrt of the mean
    squared error of the posterior mean), ``coverage_90``, ``coverage_50``
    (fraction of sensors whose truth lies in the 90 % / 50 % credible ellipse
    of a Gaussian fit to its samples), ``mean_variance_metric``,
    ``n_nodes``, ``n_unknown``, and, when ``crlb_cov`` is given (a dict from
    :func:`crlb`, an (N, 2, 2) array with anchor rows ignored, or an
    (N_unknown, 2, 2) array), ``crlb_rmse = sqrt(mean_i trace(CRLB_i))``
    (``inf`` for a non-identifiable network).

    Values are plain Python floats / ints / lists, so ``json.dumps`` works.
    With no unknown nodes the statistics are ``nan``.
    """
    s = _as_samples(samples)
    p = _as_positions(positions, s.shape[1])
    n = s.shape[1]
    unknown = _unknown_mask(anchors, n)
    nu = int(unknown.sum())

    E = per_sensor_error(s, p)
    V = variance_metric(s)
    err_mean = np.sum((s.mean(axis=0) - p) ** 2, axis=-1)
    cov90 = coverage_mask(s, p, 0.9)
    cov50 = coverage_mask(s, p, 0.5)

    nan = float("nan")
    out: dict[str, Any] = {
        "mean_error": _f(E[unknown].mean()) if nu else nan,
        "worst_error": _f(E[unknown].max()) if nu else nan,
        "per_sensor_error": [float(x) for x in E],
        "rmse": _f(math.sqrt(err_mean[unknown].mean())) if nu else nan,
        "coverage_90": _f(cov90[unknown].mean()) if nu else nan,
        "coverage_50": _f(cov50[unknown].mean()) if nu else nan,
        "mean_variance_metric": _f(V[unknown].mean()) if nu else nan,
        "n_nodes": int(n),
        "n_unknown": nu,
    }
    if crlb_cov is not None:
        blocks = _crlb_blocks(crlb_cov, unknown)
        if nu == 0:
            out["crlb_rmse"] = 0.0
        else:
            tr = np.trace(blocks, axis1=1, axis2=2)
            out["crlb_rmse"] = _f(math.sqrt(max(tr.mean(), 0.0))) if np.all(np.isfinite(tr)) else float("inf")
    return out


# --------------------------------------------------------------------------
# Fisher information and CRLB
# --------------------------------------------------------------------------
def _check_model(model):
    if not isinstance(model, MeasurementModel):
        raise ValueError(
            f"model must be a MeasurementModel (e.g. MeasurementModel('gaussian_sqrt', c=1.0)), got {model!r}"
        )


def fisher_information_range(d, model: MeasurementModel, d_min: float = D_MIN):
    """Fisher information I(d) about the true distance d in one range reading under ``model``.

    ``d`` is clamped to ``>= d_min``; vectorised over ``d`` (returns an array
    of ``d``'s shape, a float for scalar ``d``).  The formulas per kind are in
    :mod:`sensorcal_jax.models.measurement` (for a Gaussian with sd sigma(d):
    I = 1/sigma^2 + 2 (sigma'/sigma)^2).
    """
    _check_model(model)
    scalar = np.ndim(d) == 0
    out = model.fisher_information(np.maximum(np.asarray(d, dtype=float), d_min))
    return float(out) if scalar else out


def _measured_coo(measured, n):
    """(i, j, counts) of a COO ``measured``: a tuple (pairs (M, 2), counts (M,)) or a scipy.sparse matrix."""
    if sps.issparse(measured):
        m = measured.tocoo()
        if m.shape != (n, n):
            raise ValueError(f"measured must have shape ({n}, {n}); got {m.shape}")
        i, j, c = m.row.astype(np.int64), m.col.astype(np.int64), np.asarray(m.data, float)
    else:
        pairs, c = measured
        pairs = np.asarray(pairs)
        c = np.asarray(c, float).reshape(-1)
        if pairs.ndim != 2 or pairs.shape[1] != 2 or pairs.shape[0] != c.size or pairs.dtype.kind not in "iu":
            raise ValueError(
                f"measured: (pairs, counts) needs integer pairs of shape (M, 2) and M counts; got "
                f"{pairs.shape} {pairs.dtype} and {c.shape}"
            )
        i, j = pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64)
        if i.size and (min(i.min(), j.min()) < 0 or max(i.max(), j.max()) >= n):
            raise ValueError(f"measured: a pair names a node outside 0..{n - 1}")
    if not np.all(np.isfinite(c)) or np.any(c < 0):
        raise ValueError("measured must be finite and non-negative")
    return i, j, c


def crlb(
    positions,
    anchors,
    measured,
    model: MeasurementModel,
    d_min: float = D_MIN,
    cond_max: float = 1e12,
    method: str = "auto",
) -> dict:
    """Cramer-Rao lower bound for the non-anchor positions, readings distributed as ``model``.

    ``measured[i, j]`` (N x N, float) is the number of independent range
    measurements of the pair (i, j) counted in that entry (a directional data
    set has ``measured[i, j] = measured[j, i] = 1``; a symmetric one stores
    each pair once, e.g. upper triangle only).  The diagonal is ignored.
    ``measured`` may also be COO, never N x N: a tuple ``(pairs (M, 2) int,
    counts (M,))`` (row k: ``counts[k]`` readings of the pair, e.g.
    ``(problem.pairs, np.ones(M))``) or a scipy.sparse matrix.

    ``method``: "dense" (the reference below), "sparse" (Fisher information as
    scipy.sparse and the exact 2x2 blocks of J^-1 by domain decomposition,
    :mod:`sensorcal_jax.metrics_sparse`; ``fim`` is then a sparse matrix, and
    ``fim_sqrt`` and ``solve`` are added), or "auto": dense for an N x N
    ``measured``, for COO dense up to ``SPARSE_CRLB_ABOVE`` unknown nodes and
    sparse above.

    Each measurement adds ``I(d_ij) u u^T`` (``u = (x_i - x_j) / d_ij``) to the
    (i, i) and (j, j) blocks of the Fisher information J and ``-I u u^T`` to
    the (i, j), (j, i) blocks; anchor blocks are dropped.

    Returns a dict:

    * ``cov``          (N, 2, 2) diagonal 2x2 blocks of J^-1 (zeros for
      anchors; ``inf`` for unknowns when not identifiable),
    * ``rmse``         sqrt(trace(J^-1) / n_unknown) (``inf`` if not identifiable),
    * ``identifiable`` False when J is singular (cond(J) > ``cond_max``),
    * ``fim``          the (2 n_unknown, 2 n_unknown) Fisher information J,
      coordinates ordered (x_0, y_0, x_1, y_1, ...) over ``unknown``,
    * ``unknown``      the int indices of the non-anchor nodes,
    * ``cond``         the condition number of J.
    """
    _check_model(model)
    if method not in ("auto", "dense", "sparse"):
        raise ValueError(f"method must be 'auto', 'dense' or 'sparse', got {method!r}")
    p = _as_positions(positions)
    n = p.shape[0]
    coo = isinstance(measured, tuple) or hasattr(measured, "tocoo")
    if coo:
        i, j, c = _measured_coo(measured, n)
        unknown = _unknown_mask(anchors, n)
        if method == "sparse" or (method == "auto" and unknown.sum() > metrics_sparse.SPARSE_CRLB_ABOVE):
            if not unknown.any():
                return {
                    "cov": np.zeros((n, 2, 2)),
                    "rmse": 0.0,
                    "identifiable": True,
                    "fim": np.zeros((0, 0)),
                    "unknown": np.flatnonzero(unknown),
                    "cond": 1.0,
                }
            return metrics_sparse.crlb_sparse(
                p, unknown, i, j, c, lambda d: fisher_information_range(d, model, d_min=d_min), cond_max=cond_max
            )
        measured = np.zeros((n, n))
        np.add.at(measured, (i, j), c)
    elif method == "sparse":
        W = np.asarray(measured, dtype=float)
        if W.shape != (n, n):
            raise ValueError(f"measured must have shape ({n}, {n}); got {W.shape}")
        i, j = np.nonzero(W)
        return crlb(positions, anchors, (np.stack([i, j], 1), W[i, j]), model, d_min, cond_max, "sparse")
    W = np.asarray(measured, dtype=float)
    if W.shape != (n, n):
        raise ValueError(f"measured must have shape ({n}, {n}); got {W.shape}")
    if not np.all(np.isfinite(W)) or np.any(W < 0):
        raise ValueError("measured must be finite and non-negative")
    W = W.copy()
    np.fill_diagonal(W, 0.0)
    unknown = _unknown_mask(anchors, n)
    uidx = np.flatnonzero(unknown)
    nu = uidx.size

    cov = np.zeros((n, 2, 2))
    if nu == 0:
        return {"cov": cov, "rmse": 0.0, "identifiable": True, "fim": np.zeros((0, 0)), "unknown": uidx, "cond": 1.0}

    diff = p[:, None, :] - p[None, :, :]  # (N, N, 2)
    dist = np.linalg.norm(diff, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(dist[..., None] > 0, diff / dist[..., None], 0.0)
    info = fisher_information_range(dist, model, d_min=d_min)
    w = (W + W.T) * info  # total information of pair {i, j}; symmetric
    M = w[..., None, None] * u[..., :, None] * u[..., None, :]  # (N, N, 2, 2)
    K = -M
    K[np.arange(n), np.arange(n)] = M.sum(axis=1)
    J = K[np.ix_(uidx, uidx)].transpose(0, 2, 1, 3).reshape(2 * nu, 2 * nu)
    J = 0.5 * (J + J.T)

    ev = np.linalg.eigvalsh(J)
    if ev[-1] <= 0 or not np.all(np.isfinite(ev)):
        cond = float("inf")
    else:
        cond = float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")
    identifiable = bool(np.isfinite(cond) and cond <= cond_max)

    if identifiable:
        Jinv = np.linalg.inv(J)
        Jinv = 0.5 * (Jinv + Jinv.T)
        blocks = np.stack([Jinv[2 * a : 2 * a + 2, 2 * a : 2 * a + 2] for a in range(nu)])
        cov[uidx] = blocks
        rmse = float(math.sqrt(max(np.trace(Jinv), 0.0) / nu))
    else:
        cov[uidx] = np.inf
        rmse = float("inf")
    return {"cov": cov, "rmse": rmse, "identifiable": identifiable, "fim": J, "unknown": uidx, "cond": cond}


def ideal_posterior_scores(
    positions,
    crlb_result: dict,
    lower=None,
    upper=None,
    *,
    threshold: float = 5.0,
    n_data: int = 40,
    n_samples: int = 200,
    rng=None,
) -> dict:
    """What an exact sampler would score on this network, by Monte Carlo under the CRLB.

    The reference a sampler's Eq. 6.3 errors should be judged against: the
    posterior of an efficient estimator is approximated as N(mu, C) with C =
    J^-1 (the joint CRLB of ``crlb_result``) and mu - truth ~ N(0, C) over data
    sets (a sparse ``crlb_result`` draws them as J^-1 A^T e, e ~ N(0, I), with
    J = A^T A, never forming J^-1); each sensor's posterior is then truncated to its prior box
    [lower, upper] (N x 2, optional) by rejection.  For ``n_data`` simulated
    data sets, E_i = mean over ``n_samples`` posterior draws of |x - truth_i|.

    Returns ``p_worst_lt`` (share of data sets whose worst sensor has E_i <
    ``threshold``), ``mean_error`` (mean E_i), ``worst_error`` (mean over data
    sets of max E_i) and ``n_data``.  Not identifiable -> all NaN.
    """
    p = _as_positions(positions)
    uidx = np.asarray(crlb_result["unknown"], int)
    nan = float("nan")
    if not crlb_result["identifiable"] or uidx.size == 0:
        return {"p_worst_lt": nan, "mean_error": nan, "worst_error": nan, "n_data": int(n_data)}
    rng = np.random.default_rng(rng)
    if crlb_result.get("solve") is not None:  # sparse CRLB: mu - truth = J^-1 A^T e ~ N(0, J^-1), J = A^T A
        A, solve = crlb_result["fim_sqrt"], crlb_result["solve"]
        draw = lambda: solve(A.T @ rng.standard_normal(A.shape[0]))
        Lb = np.linalg.cholesky(np.asarray(crlb_result["cov"], float)[uidx])
    else:
        C = np.linalg.inv(crlb_result["fim"])
        C = 0.5 * (C + C.T)
        L = np.linalg.cholesky(C)
        draw = lambda: L @ rng.standard_normal(L.shape[0])
        Lb = np.stack([np.linalg.cholesky(C[2 * a : 2 * a + 2, 2 * a : 2 * a + 2]) for a in range(uidx.size)])
    truth = p[uidx]
    lo = None if lower is None else np.asarray(lower, float)[uidx]
    hi = None if upper is None else np.asarray(upper, float)[uidx]
    worst, means = [], []
    for _ in range(int(n_data)):
        mu = truth + draw().reshape(-1, 2)
        z = mu[:, None, :] + np.einsum("acd,asd->asc", Lb, rng.standard_normal((uidx.size, n_samples, 2)))
        dist = np.linalg.norm(z - truth[:, None, :], axis=-1)  # (n_unknown, n_samples)
        if lo is not None:
            ok = np.all((z >= lo[:, None, :]) & (z <= hi[:, None, :]), axis=-1)
            ok |= ~ok.any(axis=1, keepdims=True)  # a posterior entirely outside its box: keep it whole
            E = (dist * ok).sum(1) / ok.sum(1)
        else:
            E = dist.mean(1)
        worst.append(E.max())
        means.append(E.mean())
    worst = np.array(worst)
    return {
        "p_worst_lt": float(np.mean(worst < threshold)),
        "mean_error": float(np.mean(means)),
        "worst_error": float(worst.mean()),
        "n_data": int(n_data),
    }
