"""A global starting point for range-only localization of large networks: MDS-MAP, then a MAP refinement.

With a sensing range far smaller than the area, a sampler started from the beacons alone grows the
map outwards and can fold or drift into a wrong basin (issue 16: 1000 sensors, mean error 77 where
the CRLB is 1.9).  This module places every node at once, before any sampling:

1. **MDS-MAP** (Shang, Ruml, Zhang & Fromherz, MobiHoc 2003): the reading graph (an edge per
   measured pair, weighted by its mean reading), shortest-path distances over it as stand-ins for
   the Euclidean ones, classical multidimensional scaling to two dimensions; above
   ``landmark_above`` nodes *landmark* MDS (de Silva & Tenenbaum 2004): MDS of ``n_landmarks``
   farthest-point landmarks, the other nodes placed by distance-based triangulation, so the cost is
   O(L N) shortest paths and no N x N matrix.
2. **Anchoring**: the similarity transform (rotation or reflection, scale, translation) taking the
   MDS coordinates of the anchors onto their known positions (Umeyama); with fewer than three
   non-collinear anchors the frame is left as MDS gives it (``anchored = False``).
3. **MAP refinement**: optax L-BFGS on the model's own log density (``models.range.logdensity``, the
   beacons fixed), the free nodes clipped into the prior box (the density's support) at the end.

``initialize(problem)`` returns the three stages' positions; ``experiments`` and the tests score them
against the CRLB.  The NumPy pieces (shortest paths, MDS, Procrustes) are plain SciPy; the refinement
is JAX (float32, jitted, one compiled program per network shape).
"""

from __future__ import annotations

import time
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from ...models import range as rg
from .prepare import prepare_problem
from .settings import PSLPSettings

__all__ = [
    "InitResult",
    "reading_graph",
    "reading_graph_coo",
    "classical_mds",
    "landmark_mds",
    "similarity_align",
    "mds_map",
    "refine_map",
    "initialize",
]


class InitResult(NamedTuple):
    mds: np.ndarray  # (N, 2) MDS-MAP positions after anchoring
    refined: np.ndarray  # (N, 2) after the MAP refinement
    anchored: bool
    landmarks: int  # 0: full MDS
    map_iterations: int
    map_grad_norm: float
    mds_seconds: float
    map_seconds: float


def reading_graph(ranges, directional: bool = True):
    """(N, N) readings (NaN = none) -> symmetric scipy sparse graph of the measured pairs, weight = mean reading."""
    r = np.asarray(ranges, float)
    n = r.shape[0]
    ok = np.isfinite(r)
    np.fill_diagonal(ok, False)
    both = ok & ok.T
    val = np.where(ok, r, 0.0)
    mean = np.where(both, 0.5 * (val + val.T), val + val.T)  # one reading per direction or one per pair
    i, j = np.nonzero(np.triu(ok | ok.T, 1))
    w = np.maximum(mean[i, j], 1e-9)  # a zero reading is still an edge (csgraph drops explicit zeros)
    g = coo_matrix((np.r_[w, w], (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
    return g


def reading_graph_coo(n: int, pairs, readings):
    """:func:`reading_graph` from the counted readings as COO (``RangeProblem.readings_coo()``), O(M log M): an
    edge per measured pair, weight = the mean of its readings (one per direction or one per pair)."""
    p = np.asarray(pairs, np.int64).reshape(-1, 2)
    lo, hi = np.minimum(p[:, 0], p[:, 1]), np.maximum(p[:, 0], p[:, 1])
    key, inv = np.unique(lo * n + hi, return_inverse=True)
    cnt = np.bincount(inv, minlength=key.size)
    tot = np.bincount(inv, np.asarray(readings, float), key.size)
    mean = np.where(cnt == 2, 0.5 * tot, tot)  # 0.5 (a + b) as the dense graph, exactly
    i, j = key // n, key % n
    w = np.maximum(mean, 1e-9)
    return coo_matrix((np.r_[w, w], (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()


def classical_mds(D) -> np.ndarray:
    """(n, n) distances -> (n, 2) coordinates: double centring of D^2 and its top two eigenvectors."""
    D = np.asarray(D, float)
    n = D.shape[0]
    J = np.eye(n) - 1.0 / n
    B = -0.5 * J @ (D * D) @ J
    vals, vecs = np.linalg.eigh(B)
    top = np.argsort(vals)[::-1][:2]
    return vecs[:, top] * np.sqrt(np.maximum(vals[top], 0.0))


def _farthest_points(graph, n_landmarks, start=0):
    """Landmarks by farthest-point sampling on graph distances; returns (indices, their distance rows (L, N))."""
    idx = [start]
    rows = [dijkstra(graph, indices=start)]
    nearest = rows[0].copy()
    for _ in range(n_landmarks - 1):
        nxt = int(np.argmax(np.where(np.isfinite(nearest), nearest, -1.0)))
        idx.append(nxt)
        rows.append(dijkstra(graph, indices=nxt))
        nearest = np.minimum(nearest, rows[-1])
    return np.array(idx), np.vstack(rows)


def landmark_mds(D_landmarks, landmarks) -> np.ndarray:
    """(L, N) distances from L landmarks to every node -> (N, 2): MDS of the landmarks, then distance-based
    triangulation of every node (de Silva & Tenenbaum 2004, Eq. 3: x = -1/2 L# (delta - mean delta))."""
    D = np.asarray(D_landmarks, float)
    Dl = D[:, landmarks]
    L = Dl.shape[0]
    J = np.eye(L) - 1.0 / L
    B = -0.5 * J @ (Dl * Dl) @ J
    vals, vecs = np.linalg.eigh(B)
    top = np.argsort(vals)[::-1][:2]
    lam = np.maximum(vals[top], 1e-12)
    pinv = vecs[:, top].T / np.sqrt(lam)[:, None]  # (2, L)
    delta = D * D
    mean = (Dl * Dl).mean(axis=1)
    return (-0.5 * pinv @ (delta - mean[:, None])).T


def similarity_align(src, dst):
    """Umeyama: scale s, orthogonal R (reflections allowed) and t minimising sum ||s R src_i + t - dst_i||^2."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a)
    R = U @ Vt
    s = S.sum() / max(np.sum(a * a), 1e-300)
    return s, R, md - s * R @ ms


def mds_map(problem, landmark_above: int = 1500, n_landmarks: int = 100, seed: int = 0):
    """MDS-MAP positions (N, 2) of a ``RangeProblem`` (steps 1-2 of the module docstring); returns
    (positions, anchored, n_landmarks used).  Reads the problem as COO (dense or sparse form); above
    ``landmark_above`` nodes only (L, N) shortest-path rows are computed, never N x N."""
    n = problem.n_nodes
    g = reading_graph_coo(n, *problem.readings_coo())
    n_comp, labels = connected_components(g, directed=False)
    if n_comp > 1:
        sizes = np.bincount(labels)
        small = np.flatnonzero(labels != np.argmax(sizes))
        raise ValueError(
            f"the reading graph has {n_comp} connected components: nodes {small[:12].tolist()}"
            f"{' ...' if small.size > 12 else ''} share no chain of readings with the rest"
        )
    if n <= landmark_above:
        X = classical_mds(dijkstra(g))
        used = 0
    else:
        start = int(np.random.default_rng(seed).integers(n))
        idx, rows = _farthest_points(g, min(n_landmarks, n), start)
        X = landmark_mds(rows, idx)
        used = len(idx)
    anchors = np.asarray(problem.anchors, int)
    ap = np.asarray(problem.anchor_positions, float)
    anchored = anchors.size >= 3 and np.linalg.matrix_rank(ap - ap.mean(0), tol=1e-6) == 2
    if anchored:
        s, R, t = similarity_align(X[anchors], ap)
        X = s * X @ R.T + t
        X[anchors] = ap
    return X, bool(anchored), used


def refine_map(model, data: rg.RangeData, x0, max_steps: int = 2000, tol: float = 1e-2):
    """optax L-BFGS on ``models.range.logdensity`` from x0 (N, 2); fixed nodes stay put.  The free nodes move
    without the prior box during the solve (a logistic map into the box, tried first, slowed L-BFGS down
    near the edges: at 1000 sensors 3000 iterations ended 1.6x further from the truth) and are clipped into it
    at the end.  Returns (positions (N, 2), iterations, final gradient max-norm)."""
    fixed = np.asarray(data.fixed, bool)
    lo, hi = np.asarray(data.lower, float), np.asarray(data.upper, float)
    open_data = data._replace(
        lower=jnp.asarray(np.where(fixed[:, None], lo, -1e9), data.lower.dtype),
        upper=jnp.asarray(np.where(fixed[:, None], hi, 1e9), data.upper.dtype),
    )
    x0 = np.asarray(x0, float).copy()
    x0[fixed] = lo[fixed]
    x, n_it, g = _solve(
        model, open_data, jnp.asarray(x0, jnp.float32), jnp.asarray(fixed), int(max_steps), jnp.float32(tol)
    )
    x = np.clip(np.array(x, float), lo, hi)
    x[fixed] = lo[fixed]
    return x, int(n_it), float(g)


def _objective(x, model, data, fixed):
    x = jnp.where(fixed[:, None], data.lower, x)
    return -rg.logdensity(model, data, x[..., None])[0]


@partial(jax.jit, static_argnums=(0, 4))
def _solve(model, data, x0, fixed, max_steps, tol):
    f = lambda x: _objective(x, model, data, fixed)
    opt = optax.lbfgs()
    vg = optax.value_and_grad_from_state(f)

    def body(c):
        x, st, i, _ = c
        v, g = vg(x, state=st)
        g = jnp.where(fixed[:, None], 0.0, g)
        upd, st = opt.update(g, st, x, value=v, grad=g, value_fn=f)
        return optax.apply_updates(x, upd), st, i + 1, jnp.max(jnp.abs(g))

    c = (x0, opt.init(x0), jnp.int32(0), jnp.asarray(jnp.inf, x0.dtype))
    x, _, n, g = jax.lax.while_loop(lambda c: (c[2] < max_steps) & (c[3] > tol), body, c)
    return x, n, g


def initialize(
    problem,
    model=None,
    settings=None,
    landmark_above: int = 1500,
    n_landmarks: int = 100,
    map_steps: int = 2000,
    seed: int = 0,
) -> InitResult:
    """MDS-MAP, anchoring and the MAP refinement of a ``RangeProblem`` (module docstring)."""
    model = model or rg.MeasurementModel("gaussian_sqrt")
    settings = settings or PSLPSettings()
    t0 = time.perf_counter()
    X, anchored, used = mds_map(problem, landmark_above, n_landmarks, seed)
    t1 = time.perf_counter()
    prep = prepare_problem(problem, settings, lognormal=model.log_readings)
    refined, n_it, g = refine_map(model, prep.data, X, map_steps)
    return InitResult(X, refined, anchored, used, n_it, g, t1 - t0, time.perf_counter() - t1)
