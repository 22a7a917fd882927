"""The RSS baselines a user would otherwise run (Patwari et al. 2003, log-normal shadowing), and the CRLB.

The channel: a reading of the directed link i -> j is y = P0 - 10 n log10(d_ij / 1 m) + noise of total sd
sigma, the two directions' (and repeats') noise correlated by rho (``sim.rss_network`` says how).

- :func:`fit_channel`: least squares of y on -10 log10 d for (P0, n), sigma the residual sd, rho the two
  directions' residual correlation; on anchor-anchor links (:func:`anchor_channel`, the start a user has) or
  on all links with the true positions (the oracle channel, for scoring only);
- :func:`rss_distances`: the per-pair distance estimate 10^((P0 - mean dB) / (10 n));
- :func:`mds_map_rss`: MDS-MAP (shortest paths, classical MDS, similarity alignment onto the anchors);
- :func:`rss_ml`: maximum likelihood with the channel (P0, n) estimated jointly with the positions;
- :func:`crlb_rss`: the Cramer-Rao bound with the channel known, correlated shadowing included.

Every function has an arrays-level form (tx, rx, rss_db, ...); the ``problem`` forms are thin wrappers that read
an ``RSSProblem``'s attributes (``tx``, ``rx``, ``rss_db``, ``anchors``, ``anchor_positions``, ``n_nodes``).
NumPy and SciPy only (``initial_map``, whose MDS and alignment are reused, imports JAX for its refinement).
"""

from __future__ import annotations

import numpy as np
import scipy.optimize
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from .initial_map import classical_mds, reading_graph, similarity_align

__all__ = [
    "fit_channel",
    "anchor_channel",
    "anchor_channel_arrays",
    "rss_distances",
    "mds_map_rss",
    "mds_map_rss_arrays",
    "rss_ml",
    "rss_ml_arrays",
    "crlb_rss",
]

_LN10 = np.log(10.0)
_EPS_D2 = 1e-6  # m^2 added to squared distances in the ML fit: keeps its residuals smooth at coincident nodes
_DENSE_MAX = 20_000_000  # Jacobian entries above which the ML fit goes sparse (trust-region, LSMR)
#: the fallback path-loss exponent of :func:`anchor_channel` (free space) when the anchor links cannot fit n
FALLBACK_N = 2.0


def _links(tx, rx, rss_db):
    tx, rx, y = np.asarray(tx, np.int64), np.asarray(rx, np.int64), np.asarray(rss_db, float)
    if tx.ndim != 1 or tx.shape != rx.shape or tx.shape != y.shape:
        raise ValueError(f"tx, rx and rss_db must be 1-D of one length, got {tx.shape}, {rx.shape}, {y.shape}")
    if np.any(tx == rx):
        raise ValueError("a reading with tx == rx (a node hearing itself)")
    if not np.all(np.isfinite(y)):
        raise ValueError("rss_db has non-finite readings")
    return tx, rx, y


def _anchor_mask(anchors, n_nodes):
    """A bool mask (N,) from a mask or an index array."""
    a = np.asarray(anchors)
    if a.dtype == bool:
        if a.shape != (n_nodes,):
            raise ValueError(f"an anchor mask must be ({n_nodes},), got {a.shape}")
        return a.copy()
    mask = np.zeros(n_nodes, bool)
    mask[a.astype(np.int64).reshape(-1)] = True
    return mask


def _pair_index(tx, rx, n_nodes):
    """Per reading: the index of its undirected pair, of its directed link, and the pairs' (lo, hi) nodes."""
    lo, hi = np.minimum(tx, rx), np.maximum(tx, rx)
    keys, pair = np.unique(lo * n_nodes + hi, return_inverse=True)
    _, link = np.unique(tx * n_nodes + rx, return_inverse=True)
    return pair, link, keys // n_nodes, keys % n_nodes


def _direction_correlation(tx, rx, resid, n_nodes):
    """The two directions' residual correlation over the pairs read both ways: mean over those pairs of
    mean(r_i->j) mean(r_j->i) (every cross product of the two directions' readings) over the mean over the same
    pairs of mean(r^2); NaN when no pair is read both ways.  With one reading per direction this is
    sum r_ij r_ji / sum (r_ij^2 + r_ji^2) / 2, the correlation of an exchangeable pair with zero mean."""
    pair, _, _, _ = _pair_index(tx, rx, n_nodes)
    fwd = tx < rx
    n_p = pair.max() + 1 if pair.size else 0
    c_f, c_b = np.bincount(pair[fwd], minlength=n_p), np.bincount(pair[~fwd], minlength=n_p)
    both = (c_f > 0) & (c_b > 0)
    if not both.any():
        return float("nan")
    s_f = np.bincount(pair[fwd], resid[fwd], n_p)
    s_b = np.bincount(pair[~fwd], resid[~fwd], n_p)
    sq = np.bincount(pair, resid * resid, n_p) / np.maximum(c_f + c_b, 1)
    cross, var = np.mean(s_f[both] / c_f[both] * s_b[both] / c_b[both]), np.mean(sq[both])
    return float(cross / var) if var > 0 else float("nan")


def _select(tx, rx, y, pairs_mask, n_nodes):
    if pairs_mask is None:
        return tx, rx, y
    m = np.asarray(pairs_mask, bool)
    if m.ndim == 2:
        if m.shape != (n_nodes, n_nodes):
            raise ValueError(f"a pairs mask of ordered pairs must be ({n_nodes}, {n_nodes}), got {m.shape}")
        m = m[tx, rx]
    elif m.shape != tx.shape:
        raise ValueError(f"a pairs mask over readings must be ({tx.size},), got {m.shape}")
    return tx[m], rx[m], y[m]


def fit_channel(tx, rx, rss_db, positions, pairs_mask=None) -> dict:
    """(P0, n) by least squares of y on -10 log10 d over the readings (those of ``pairs_mask``: (M,) over the
    readings, or (N, N) over the ordered pairs (tx, rx)), d from ``positions`` (N, 2; only the used readings'
    nodes need finite ones); ``sigma`` the residual sd (ddof 2), ``rho`` the two directions' residual
    correlation (:func:`_direction_correlation`, NaN when no pair is read both ways).  Needs readings at two
    distinct distances at least.  Returns dict(p0, n, sigma, rho, n_readings)."""
    pos = np.asarray(positions, float)
    tx, rx, y = _links(tx, rx, rss_db)
    tx, rx, y = _select(tx, rx, y, pairs_mask, pos.shape[0])
    d = np.linalg.norm(pos[tx] - pos[rx], axis=1)
    if not np.all(np.isfinite(d)) or np.any(d <= 0):
        raise ValueError("a used reading's nodes have no finite position, or coincide (d = 0)")
    x = -10.0 * np.log10(d)
    if np.unique(np.round(d, 9)).size < 2:
        raise ValueError(f"fitting (P0, n) needs readings at 2 distinct distances, got {np.unique(d).size}")
    A = np.stack([np.ones_like(x), x], 1)
    (p0, n), *_ = np.linalg.lstsq(A, y, rcond=None)
    r = y - A @ np.array([p0, n])
    sigma = float(np.sqrt(r @ r / (y.size - 2))) if y.size > 2 else float("nan")
    rho = _direction_correlation(tx, rx, r, pos.shape[0])
    return dict(p0=float(p0), n=float(n), sigma=sigma, rho=rho, n_readings=int(y.size))


def anchor_channel_arrays(tx, rx, rss_db, anchors, anchor_positions) -> dict:
    """:func:`fit_channel` on the anchor-anchor readings (the channel a user can know without the truth), with
    ``method="fit"``.  With fewer than 2 distinct anchor distances (2 anchors; 3 anchors on an equilateral
    triangle) the slope is not identified, and a fitted n <= 0 (few anchor links, strong shadowing: 4 corner
    anchors give 12 readings at 3 distances) has no distance in it: then the fallback sets n = ``FALLBACK_N``
    (2, free space) and P0 the median of y + 10 n log10 d over the anchor readings, sigma the sd of those
    (ddof 1), ``method="fallback"``.  Raises when no reading joins two anchors."""
    ap = np.asarray(anchor_positions, float)
    mask = _anchor_mask(anchors, ap.shape[0])
    tx, rx, y = _links(tx, rx, rss_db)
    keep = mask[tx] & mask[rx]
    if not keep.any():
        raise ValueError("no reading joins two anchors: the channel cannot be calibrated from the anchors")
    d = np.linalg.norm(ap[tx[keep]] - ap[rx[keep]], axis=1)
    if np.unique(np.round(d, 9)).size >= 2:
        fit = fit_channel(tx, rx, y, ap, keep)
        if fit["n"] > 0:
            return {**fit, "method": "fit"}
    n = FALLBACK_N
    z = y[keep] + 10.0 * n * np.log10(d)
    p0 = float(np.median(z))
    r = y[keep] - (p0 - 10.0 * n * np.log10(d))
    sigma = float(np.sqrt(np.sum((z - z.mean()) ** 2) / (z.size - 1))) if z.size > 1 else float("nan")
    rho = _direction_correlation(tx[keep], rx[keep], r, ap.shape[0])
    return dict(p0=p0, n=n, sigma=sigma, rho=rho, n_readings=int(z.size), method="fallback")


def anchor_channel(problem) -> dict:
    """:func:`anchor_channel_arrays` of an ``RSSProblem``."""
    return anchor_channel_arrays(problem.tx, problem.rx, problem.rss_db, problem.anchors, problem.anchor_positions)


def rss_distances(tx, rx, rss_db, p0, n, n_nodes) -> np.ndarray:
    """(N, N) symmetric distance estimates 10^((P0 - ybar) / (10 n)), ybar the mean dB of all the pair's readings
    (both directions and repeats); NaN where the pair has no reading (and on the diagonal)."""
    tx, rx, y = _links(tx, rx, rss_db)
    if not n > 0:
        raise ValueError(f"the path-loss exponent n must be > 0, got {n}")
    pair, _, lo, hi = _pair_index(tx, rx, int(n_nodes))
    ybar = np.bincount(pair, y) / np.bincount(pair)
    D = np.full((int(n_nodes), int(n_nodes)), np.nan)
    D[lo, hi] = D[hi, lo] = 10.0 ** ((p0 - ybar) / (10.0 * n))
    return D


def mds_map_rss_arrays(tx, rx, rss_db, anchors, anchor_positions, p0, n) -> np.ndarray:
    """MDS-MAP (Shang et al. 2003) on RSS: the :func:`rss_distances` graph, shortest paths over it for every
    pair, classical MDS to 2-D, the similarity transform (Umeyama, reflections allowed) taking the anchors'
    MDS coordinates onto their known positions; (N, 2) with the anchors exactly at their positions.  Needs a
    connected reading graph and 3 non-collinear anchors."""
    ap = np.asarray(anchor_positions, float)
    n_nodes = ap.shape[0]
    mask = _anchor_mask(anchors, n_nodes)
    if mask.sum() < 3 or np.linalg.matrix_rank(ap[mask] - ap[mask].mean(0), tol=1e-6) < 2:
        raise ValueError("MDS-MAP's alignment needs at least 3 non-collinear anchors")
    g = reading_graph(rss_distances(tx, rx, rss_db, p0, n, n_nodes))
    n_comp, labels = connected_components(g, directed=False)
    if n_comp > 1:
        small = np.flatnonzero(labels != np.argmax(np.bincount(labels)))
        raise ValueError(f"the reading graph has {n_comp} connected components: nodes {small[:12].tolist()} ...")
    X = classical_mds(dijkstra(g))
    s, R, t = similarity_align(X[mask], ap[mask])
    X = s * X @ R.T + t
    X[mask] = ap[mask]
    return X


def mds_map_rss(problem, channel) -> np.ndarray:
    """:func:`mds_map_rss_arrays` of an ``RSSProblem`` with ``channel``'s ``p0`` and ``n`` (e.g.
    :func:`anchor_channel`)."""
    return mds_map_rss_arrays(
        problem.tx, problem.rx, problem.rss_db, problem.anchors, problem.anchor_positions, channel["p0"], channel["n"]
    )


def _ml_residuals(theta, tx, rx, y, free_idx, X, n_free):
    X = X.copy()
    X[free_idx] = theta[: 2 * n_free].reshape(-1, 2)
    p0, n = theta[-2], theta[-1]
    diff = X[tx] - X[rx]
    d2 = np.sum(diff * diff, 1) + _EPS_D2
    return y - (p0 - 5.0 * n * np.log10(d2)), diff, d2


def _ml_jacobian(theta, tx, rx, y, free_idx, X, n_free, col):
    """d residual / d theta: p0 -> -1, n -> 10 log10 d, x_tx -> 10 n / ln10 (x_tx - x_rx) / d^2, x_rx -> minus it."""
    _, diff, d2 = _ml_residuals(theta, tx, rx, y, free_idx, X, n_free)
    m = y.size
    g = (10.0 * theta[-1] / _LN10) * diff / d2[:, None]  # (M, 2)
    rows, cols, vals = [np.arange(m), np.arange(m)], [np.full(m, 2 * n_free), np.full(m, 2 * n_free + 1)], []
    vals += [-np.ones(m), 5.0 * np.log10(d2)]
    for node, sign in ((tx, 1.0), (rx, -1.0)):
        c = col[node]
        ok = c >= 0
        for k in (0, 1):
            rows.append(np.flatnonzero(ok))
            cols.append(2 * c[ok] + k)
            vals.append(sign * g[ok, k])
    J = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, 2 * n_free + 2))
    return J.toarray() if m * (2 * n_free + 2) <= _DENSE_MAX else J.tocsr()


def rss_ml_arrays(tx, rx, rss_db, anchors, anchor_positions, x0, p0, n, max_nfev=None) -> dict:
    """RSS maximum likelihood with the channel estimated jointly: minimise sum_k (y_k - (P0 - 10 n log10 d_k))^2
    over the non-anchor positions and (P0, n) with ``scipy.optimize.least_squares`` (Levenberg-Marquardt on the
    analytic Jacobian; the trust-region method on a sparse one for large networks), from ``x0`` (N, 2; e.g.
    MDS-MAP) and (``p0``, ``n``), the anchors fixed at their positions; d_k = sqrt(|x_tx - x_rx|^2 + 1e-6).
    The readings are weighted equally: with every pair read equally often those are the GLS weights of the
    correlated shadowing too, so the fit is the Gaussian ML then.  Returns dict(positions (N, 2), p0, n,
    sigma = sqrt(2 cost / (M - P)), cost, success, nfev, message)."""
    ap = np.asarray(anchor_positions, float)
    n_nodes = ap.shape[0]
    mask = _anchor_mask(anchors, n_nodes)
    tx, rx, y = _links(tx, rx, rss_db)
    X = np.asarray(x0, float).copy()
    if X.shape != (n_nodes, 2) or not np.all(np.isfinite(X[~mask])):
        raise ValueError(f"x0 must be ({n_nodes}, 2) with finite non-anchor positions")
    X[mask] = ap[mask]
    free_idx = np.flatnonzero(~mask)
    col = np.full(n_nodes, -1)
    col[free_idx] = np.arange(free_idx.size)
    theta0 = np.r_[X[free_idx].ravel(), float(p0), float(n)]
    args = (tx, rx, y, free_idx, X, free_idx.size)
    fun = lambda th: _ml_residuals(th, *args)[0]
    jac = lambda th: _ml_jacobian(th, *args, col)
    if y.size * theta0.size > _DENSE_MAX or y.size < theta0.size:
        res = scipy.optimize.least_squares(fun, theta0, jac=jac, method="trf", x_scale="jac", max_nfev=max_nfev)
    else:  # MINPACK's own QR: the trust-region SVD was 30x slower with BLAS threads oversubscribed
        res = scipy.optimize.least_squares(fun, theta0, jac=jac, method="lm", x_scale="jac", max_nfev=max_nfev)
    Xhat = X.copy()
    Xhat[free_idx] = res.x[: 2 * free_idx.size].reshape(-1, 2)
    dof = y.size - theta0.size
    return dict(
        positions=Xhat,
        p0=float(res.x[-2]),
        n=float(res.x[-1]),
        sigma=float(np.sqrt(2.0 * res.cost / dof)) if dof > 0 else float("nan"),
        cost=float(res.cost),
        success=bool(res.success),
        nfev=int(res.nfev),
        message=str(res.message),
    )


def rss_ml(problem, x0, channel0) -> dict:
    """:func:`rss_ml_arrays` of an ``RSSProblem`` from ``x0`` and ``channel0``'s ``p0`` and ``n``."""
    return rss_ml_arrays(
        problem.tx,
        problem.rx,
        problem.rss_db,
        problem.anchors,
        problem.anchor_positions,
        x0,
        channel0["p0"],
        channel0["n"],
    )


def crlb_rss(positions, anchors, tx, rx, n, sigma, rho=0.0, shared=True) -> dict:
    """The Cramer-Rao bound of the non-anchor coordinates under log-normal shadowing with the channel (n, sigma,
    rho) known (Patwari et al. 2003, correlated readings added).  The readings fall into groups of m sharing one
    mean mu = P0 - 10 n log10 d (so one gradient g = dmu/dx) and the covariance Sigma = (1 - rho) sigma^2 I +
    rho sigma^2 J: ``shared=True`` a group per undirected pair (both directions and repeats share the pair's
    shadowing), ``shared=False`` a group per directed link (repeats only).  A group adds g g^T 1^T Sigma^-1 1 =
    g g^T m / ((1 - rho) sigma^2 + m rho sigma^2) to the FIM; with rho = 0 that is Patwari's
    b^2 (x_i - x_j)(x_i - x_j)^T / d^4 per reading, b = 10 n / (sigma ln 10).

    Returns dict(cov (N, 2, 2): the bound's 2 x 2 blocks, NaN for anchors; crlb_rmse =
    sqrt(trace(F^-1) / n_unknown); identifiable: F is positive definite; fim (2U, 2U))."""
    pos = np.asarray(positions, float)
    n_nodes = pos.shape[0]
    mask = _anchor_mask(anchors, n_nodes)
    tx, rx = np.asarray(tx, np.int64), np.asarray(rx, np.int64)
    if tx.shape != rx.shape or tx.ndim != 1 or np.any(tx == rx):
        raise ValueError("tx and rx must be 1-D of one length with tx != rx")
    if not (sigma > 0 and 0.0 <= rho <= 1.0):
        raise ValueError(f"need sigma > 0 and 0 <= rho <= 1, got sigma={sigma}, rho={rho}")
    pair, link, _, _ = _pair_index(tx, rx, n_nodes)
    group = pair if shared else link
    first = np.unique(group, return_index=True)[1]
    m = np.bincount(group).astype(float)
    w = m / ((1.0 - rho) * sigma**2 + m * rho * sigma**2)
    i, j = tx[first], rx[first]
    diff = pos[i] - pos[j]
    g = -(10.0 * n / _LN10) * diff / np.sum(diff * diff, 1)[:, None]  # dmu/dx_i; dmu/dx_j = -g
    free_idx = np.flatnonzero(~mask)
    col = np.full(n_nodes, -1)
    col[free_idx] = np.arange(free_idx.size)
    rows, cols, vals = [], [], []
    for node, sign in ((i, 1.0), (j, -1.0)):
        ok = col[node] >= 0
        for k in (0, 1):
            rows.append(np.flatnonzero(ok))
            cols.append(2 * col[node][ok] + k)
            vals.append(sign * g[ok, k])
    G = coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), (first.size, 2 * free_idx.size)
    )
    G = G.tocsr()
    F = np.asarray((G.T @ G.multiply(w[:, None])).todense())
    cov = np.full((n_nodes, 2, 2), np.nan)
    ev = np.linalg.eigvalsh(F) if F.size else np.zeros(0)
    identifiable = bool(F.size and np.all(np.isfinite(F)) and ev[0] > 1e-10 * max(ev[-1], 1e-300))
    if not identifiable:
        return dict(cov=cov, crlb_rmse=float("inf"), identifiable=False, fim=F)
    C = np.linalg.inv(F)
    for a, node in enumerate(free_idx):
        cov[node] = C[2 * a : 2 * a + 2, 2 * a : 2 * a + 2]
    return dict(cov=cov, crlb_rmse=float(np.sqrt(np.trace(C) / free_idx.size)), identifiable=True, fim=F)
