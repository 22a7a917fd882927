"""The Cramer-Rao bound of a large range network: sparse Fisher information, exact 2x2 blocks of J^-1.

``metrics.crlb`` calls this for readings given as COO (pairs) above ``SPARSE_CRLB_ABOVE`` unknown nodes; the
dense ``metrics.crlb`` path is the reference the tests compare it with.

Method (exact, one level of domain decomposition): the unknown nodes are cut into a grid of spatial tiles of
about ``tile_nodes`` nodes; every reading that crosses two tiles puts one end (the one in the higher tile) into
the separator S, so the tiles' interiors share no reading.  With J = [[A, B], [B^T, C]] (A block diagonal over
the tiles) the Schur complement Sc = C - B^T A^-1 B gives J^-1 = [[A^-1 + W Sc^-1 W^T, -W Sc^-1], [., Sc^-1]]
with W = A^-1 B, so the diagonal 2x2 blocks need only dense per-tile inverses, dense Sc^-1 and W_t Sc^-1 W_t^T's
diagonal: O(N / tile * tile^3 + |S|^3) with |S| ~ a sensing-range strip along the tile edges, no N x N array.
J's condition number: its largest eigenvalue (ARPACK on J) over its smallest (ARPACK on J^-1 applied by the
same decomposition); a Cholesky factorisation that fails means J is singular (cond = inf).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigsh

__all__ = ["SPARSE_CRLB_ABOVE", "sparse_fim", "crlb_sparse", "diag_blocks_of_inverse"]

#: ``metrics.crlb`` with COO readings uses this module above this many unknown nodes (else the dense reference)
SPARSE_CRLB_ABOVE = 500


def sparse_fim(p, unknown, i, j, counts, info_fn):
    """(J (2 nu, 2 nu) csr, A (M', 2 nu) csr with J = A^T A): each reading k adds c_k I(d) u u^T to the (i, i)
    and (j, j) blocks and -c_k I u u^T to (i, j), (j, i) (u the unit vector i - j); anchors dropped."""
    n = p.shape[0]
    pos = -np.ones(n, np.int64)
    pos[unknown] = np.arange(int(unknown.sum()))
    nu2 = 2 * int(unknown.sum())
    keep = (i != j) & (unknown[i] | unknown[j]) & (counts > 0)
    i, j, c = i[keep], j[keep], counts[keep]
    diff = p[i] - p[j]
    dist = np.linalg.norm(diff, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(dist[:, None] > 0, diff / dist[:, None], 0.0)
    g = np.sqrt(c * info_fn(dist))[:, None] * u  # (M', 2): the reading's gradient row, +g at i, -g at j
    rows, cols, vals = [], [], []
    k = np.arange(i.size)
    for end, sign in ((i, 1.0), (j, -1.0)):
        ok = unknown[end]
        for a in range(2):
            rows.append(k[ok])
            cols.append(2 * pos[end[ok]] + a)
            vals.append(sign * g[ok, a])
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(i.size, nu2))
    J = (A.T @ A).tocsr()
    return 0.5 * (J + J.T), A


def _tiles(xy, tile_nodes, tiles=None):
    """Tile index of each node: a t x t grid over the nodes' bounding box, t ~ sqrt(n / tile_nodes)."""
    n = xy.shape[0]
    t = tiles if tiles is not None else max(1, int(round(math.sqrt(n / max(tile_nodes, 1)))))
    lo, hi = xy.min(0), xy.max(0)
    cell = np.floor((xy - lo) / np.maximum(hi - lo, 1e-12) * t).clip(0, t - 1).astype(np.int64)
    return cell[:, 0] * t + cell[:, 1]


class _Decomposition:
    """Per-tile dense inverses and the dense separator inverse of an SPD sparse J (2x2 node blocks)."""

    def __init__(self, J, xy, tile_nodes=600, tiles=None):
        nn = xy.shape[0]
        tile = _tiles(xy, tile_nodes, tiles)
        Jc = J.tocoo()
        a, b = Jc.row // 2, Jc.col // 2
        cross = tile[a] != tile[b]
        sep = np.zeros(nn, bool)
        sep[np.where(tile[a[cross]] > tile[b[cross]], a[cross], b[cross])] = True
        self.sep = np.flatnonzero(sep)
        sdof = np.stack([2 * self.sep, 2 * self.sep + 1], 1).ravel()
        self.sdof = sdof
        Jcsr = J.tocsr()
        Sc = Jcsr[sdof][:, sdof].toarray()
        self.parts = []
        for t in np.unique(tile[~sep]):
            nodes = np.flatnonzero((tile == t) & ~sep)
            dof = np.stack([2 * nodes, 2 * nodes + 1], 1).ravel()
            At = Jcsr[dof][:, dof].toarray()
            Ainv = sla.cho_solve(sla.cho_factor(At, lower=True), np.eye(dof.size))
            Bt = Jcsr[dof][:, sdof].tocsc()
            cols = np.flatnonzero(np.diff(Bt.indptr))  # separator dofs this tile reads
            Bd = Bt[:, cols].toarray()
            W = Ainv @ Bd
            if cols.size:
                Sc[np.ix_(cols, cols)] -= Bd.T @ W
            self.parts.append((nodes, dof, 0.5 * (Ainv + Ainv.T), cols, W))
        self.Zs = (
            sla.cho_solve(sla.cho_factor(0.5 * (Sc + Sc.T), lower=True), np.eye(sdof.size))
            if sdof.size
            else np.zeros((0, 0))
        )
        self.Zs = 0.5 * (self.Zs + self.Zs.T)
        self.n2 = 2 * nn

    def blocks(self) -> np.ndarray:
        out = np.zeros((self.n2 // 2, 2, 2))
        if self.sep.size:
            z = self.Zs.reshape(self.sep.size, 2, self.sep.size, 2)
            out[self.sep] = z[np.arange(self.sep.size), :, np.arange(self.sep.size), :]
        for nodes, _dof, Ainv, cols, W in self.parts:
            m = nodes.size
            blk = Ainv.reshape(m, 2, m, 2)[np.arange(m), :, np.arange(m), :]
            if cols.size:
                T = W @ self.Zs[np.ix_(cols, cols)]
                blk = blk + np.einsum("aik,ajk->aij", T.reshape(m, 2, -1), W.reshape(m, 2, -1))
            out[nodes] = blk
        return out

    def solve(self, rhs) -> np.ndarray:
        """J^-1 rhs (vector or (2 nu, k))."""
        rhs = np.asarray(rhs, float)
        x = np.zeros_like(rhs)
        bs = rhs[self.sdof].copy()
        ys = []
        for _nodes, dof, Ainv, cols, W in self.parts:
            y = Ainv @ rhs[dof]
            ys.append(y)
            if cols.size:
                bs[cols] -= W.T @ rhs[dof]
        xs = self.Zs @ bs
        x[self.sdof] = xs
        for (_nodes, dof, _Ainv, cols, W), y in zip(self.parts, ys):
            x[dof] = y - (W @ xs[cols] if cols.size else 0.0)
        return x


def diag_blocks_of_inverse(J, xy, tile_nodes=600, tiles=None) -> np.ndarray:
    """(nu, 2, 2) diagonal blocks of J^-1 for an SPD sparse J with node-major dofs (x_0, y_0, x_1, ...)."""
    return _Decomposition(J, xy, tile_nodes, tiles).blocks()


def crlb_sparse(p, unknown, i, j, counts, info_fn, cond_max=1e12, tile_nodes=600, tiles=None) -> dict:
    """``metrics.crlb``'s dict from COO readings: cov (N, 2, 2), rmse, identifiable, fim (sparse J), unknown,
    cond; also ``fim_sqrt`` (A, J = A^T A) and ``solve`` (b -> J^-1 b) for sampling N(0, J^-1)."""
    n = p.shape[0]
    uidx = np.flatnonzero(unknown)
    J, A = sparse_fim(p, unknown, i, j, counts, info_fn)
    cov = np.zeros((n, 2, 2))
    out = {"cov": cov, "fim": J, "fim_sqrt": A, "unknown": uidx, "solve": None}
    try:
        dec = _Decomposition(J, p[uidx], tile_nodes, tiles)
        lam_max = (
            float(eigsh(J, k=1, which="LA", return_eigenvectors=False, tol=1e-8)[0])
            if J.shape[0] > 2
            else float(np.linalg.eigvalsh(J.toarray())[-1])
        )
        op = LinearOperator(J.shape, matvec=dec.solve, dtype=float)
        try:
            inv_max = (
                float(eigsh(op, k=1, which="LA", return_eigenvectors=False, tol=1e-8)[0])
                if J.shape[0] > 2
                else float(np.linalg.eigvalsh(np.linalg.inv(J.toarray()))[-1])
            )
        except ArpackNoConvergence as e:  # the best Ritz value is a lower bound of lam_max(J^-1)
            inv_max = float(np.max(e.eigenvalues)) if len(e.eigenvalues) else float("inf")
        cond = lam_max * inv_max if inv_max > 0 else float("inf")
    except np.linalg.LinAlgError:  # a Cholesky factor failed: J is singular
        dec, cond = None, float("inf")
    identifiable = bool(np.isfinite(cond) and cond <= cond_max)
    if identifiable:
        cov[uidx] = dec.blocks()
        rmse = float(math.sqrt(max(np.trace(cov[uidx], axis1=1, axis2=2).sum(), 0.0) / uidx.size))
        out["solve"] = dec.solve
    else:
        cov[uidx] = np.inf
        rmse = float("inf")
    out.update(rmse=rmse, identifiable=identifiable, cond=cond)
    return out
