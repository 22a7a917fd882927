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
from scipy import stats

from ...models.measurement import RANGE_KINDS
from .metrics_crlb import (
    D_MIN,
    _as_positions,
    _unknown_mask,
    crlb,
    fisher_information_range,
    ideal_posterior_scores,
)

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
#: measurement model kinds understood by :func:`fisher_information_range`
RANGE_MODELS = RANGE_KINDS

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
