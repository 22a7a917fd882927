"""The sparse (COO) form of a range data set: validation of ``pairs``, ``readings``, ``n_nodes``.

One row k of ``pairs`` (M, 2) is one independent reading ``readings[k]``: node ``pairs[k, 0]`` measured its
distance to node ``pairs[k, 1]``.  ``directional=True``: (i, j) and (j, i) are two readings, each listed at most
once.  ``directional=False``: one reading per unordered pair, listed once in either orientation.  A pair listed
twice is refused (not averaged, not counted twice): the sparse and the dense file then hold the same data sets
and convert into each other without loss.  Every check is O(M log M); nothing N x N is built.
"""

from __future__ import annotations

import numpy as np

__all__ = ["validate_sparse_readings", "dense_to_coo", "coo_to_dense", "DENSE_LIMIT"]

#: a sparse problem builds its N x N ``ranges`` matrix on request only up to this many nodes (128 MiB at 4096)
DENSE_LIMIT = 4096


def _int_scalar(name, value):
    a = np.asarray(value)
    if a.shape != () or a.dtype.kind not in "iuf" or not np.isfinite(a) or a != np.round(a):
        raise ValueError(f"{name}: must be a single integer, got {value!r}")
    return int(a)


def validate_sparse_readings(data: dict, directional: bool):
    """(n_nodes, pairs (M, 2) int64, readings (M,) float64) of a sparse data dict; ValueError naming the key,
    the row and the value."""
    for req in ("pairs", "readings", "n_nodes"):
        if req not in data:
            raise ValueError(
                f"range data: sparse form (pairs, readings) needs the field {req!r} "
                f"(fields pairs (M, 2) node indices, readings (M,), n_nodes)"
            )
    n = _int_scalar("n_nodes", data["n_nodes"])
    if n < 2:
        raise ValueError(f"n_nodes: need at least 2 nodes, got {n}")
    p = np.asarray(data["pairs"])
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"pairs: expected an (M, 2) array of node indices, got shape {p.shape}")
    if p.dtype.kind not in "iuf":
        raise ValueError(f"pairs: must be integer node indices, got {p.dtype} values")
    if p.dtype.kind == "f":
        bad = ~np.isfinite(p) | (p != np.round(np.nan_to_num(p)))
        if bad.any():
            k, c = np.argwhere(bad)[0]
            raise ValueError(f"pairs: row {k} holds the non-integer index {float(p[k, c])!r}")
    p = p.astype(np.int64)
    r = np.asarray(data["readings"])
    if r.dtype.kind not in "iuf":
        raise ValueError(f"readings: must be a numeric array, got {r.dtype} values")
    r = r.astype(float)
    if r.shape != (p.shape[0],):
        raise ValueError(f"readings: expected shape ({p.shape[0]},), one reading per row of pairs, got {r.shape}")
    out = (p < 0) | (p >= n)
    if out.any():
        k, c = np.argwhere(out)[0]
        raise ValueError(
            f"pairs: row {k} names node {p[k, c]}, out of range for n_nodes = {n}"
            + (" (n_nodes too small?)" if p[k, c] >= n else "")
        )
    self_ = np.flatnonzero(p[:, 0] == p[:, 1])
    if self_.size:
        k = self_[0]
        raise ValueError(f"pairs: row {k} pairs node {p[k, 0]} with itself")
    for k in np.flatnonzero(~np.isfinite(r))[:1]:
        raise ValueError(
            f"readings: row {k} (pair {p[k, 0]} -> {p[k, 1]}) is {r[k]}; leave a pair out of pairs for 'no reading'"
        )
    for k in np.flatnonzero(r < 0)[:1]:
        raise ValueError(f"readings: negative distance {r[k]} at row {k} (pair {p[k, 0]} -> {p[k, 1]})")
    if directional:
        key = p[:, 0] * n + p[:, 1]
    else:
        key = np.minimum(p[:, 0], p[:, 1]) * n + np.maximum(p[:, 0], p[:, 1])
    order = np.argsort(key, kind="stable")
    dup = np.flatnonzero(key[order][1:] == key[order][:-1])
    if dup.size:
        a, b = sorted((int(order[dup[0]]), int(order[dup[0] + 1])))
        what = (
            f"the reading {p[a, 0]} -> {p[a, 1]}"
            if directional
            else f"the pair {{{min(p[a])}, {max(p[a])}}} (directional=False: one reading per pair)"
        )
        raise ValueError(
            f"pairs: rows {a} and {b} both hold {what}; each reading is listed once (average or "
            "drop repeats before saving)"
        )
    return n, p, r


def dense_to_coo(r: np.ndarray, directional: bool):
    """The counted readings of a validated N x N matrix (diagonal NaN): directional, every finite entry;
    otherwise the upper-triangle entry of each pair (``models.range.observation_weights``).  Row-major order."""
    ok = np.isfinite(r)
    if not directional:
        ok = np.triu(ok, 1) | (np.tril(ok, -1) & ~np.triu(ok, 1).T)
    i, j = np.nonzero(ok)
    return np.stack([i, j], 1).astype(np.int64), r[i, j].astype(float)


def coo_to_dense(n: int, pairs, readings, directional: bool) -> np.ndarray:
    """The N x N matrix of a sparse data set (NaN = no reading; a non-directional reading stored both ways)."""
    r = np.full((n, n), np.nan)
    r[pairs[:, 0], pairs[:, 1]] = readings
    if not directional:
        r[pairs[:, 1], pairs[:, 0]] = readings
    return r
