"""Cramer-Rao lower bounds of range-only localization (thesis Ch. 6): the Fisher information of one
reading, the bound (dense, or sparse by :mod:`.metrics_sparse`) and what an exact sampler would score
under it.  Plain NumPy / SciPy, no JAX; re-exported by :mod:`.metrics`, which describes the conventions
(``positions``, ``anchors``)."""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sps

from ...models.measurement import MeasurementModel
from . import metrics_sparse

D_MIN = 1e-3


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
    :mod:`sensorcal_jax.localization.range.metrics_sparse`; ``fim`` is then a sparse matrix, and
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
                return _no_unknowns(n, np.flatnonzero(unknown))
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
    uidx = np.flatnonzero(_unknown_mask(anchors, n))
    if uidx.size == 0:
        return _no_unknowns(n, uidx)
    J = _dense_fim(p, W, uidx, model, d_min)
    cond = _condition_number(J)
    identifiable = bool(np.isfinite(cond) and cond <= cond_max)
    cov = np.zeros((n, 2, 2))
    if identifiable:
        Jinv = np.linalg.inv(J)
        Jinv = 0.5 * (Jinv + Jinv.T)
        cov[uidx] = np.stack([Jinv[2 * a : 2 * a + 2, 2 * a : 2 * a + 2] for a in range(uidx.size)])
        rmse = float(math.sqrt(max(np.trace(Jinv), 0.0) / uidx.size))
    else:
        cov[uidx] = np.inf
        rmse = float("inf")
    return {"cov": cov, "rmse": rmse, "identifiable": identifiable, "fim": J, "unknown": uidx, "cond": cond}


def _no_unknowns(n, uidx) -> dict:
    """The bound of a network whose nodes are all anchors: nothing to estimate."""
    return {
        "cov": np.zeros((n, 2, 2)),
        "rmse": 0.0,
        "identifiable": True,
        "fim": np.zeros((0, 0)),
        "unknown": uidx,
        "cond": 1.0,
    }


def _dense_fim(p, W, uidx, model, d_min) -> np.ndarray:
    """The (2 nu, 2 nu) Fisher information of the unknowns ``uidx`` from the (N, N) reading counts ``W``
    (diagonal zero): ``I(d_ij) u u^T`` on the (i, i), (j, j) blocks and minus that on (i, j), (j, i)."""
    n, nu = p.shape[0], uidx.size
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
    return 0.5 * (J + J.T)


def _condition_number(J) -> float:
    """cond(J) from its eigenvalues; inf when J is not positive definite (or not finite)."""
    ev = np.linalg.eigvalsh(J)
    if ev[-1] <= 0 or not np.all(np.isfinite(ev)):
        return float("inf")
    return float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")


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
