"""NICO, the co-occurrence EM of Rabbat, Figueiredo & Nowak (IEEE T-IT 54(9), 2008), on the Ch.4 windows.

NICO's data are *co-occurrence* sets: each observation is the set of nodes one
path visited, its order lost; the path is a Markov chain (initial distribution
pi, transition matrix A) visiting each node at most once.  The likelihood of a
set x sums over its orderings z:

    p(x) = sum_{z in perm(x)} pi[z_1] prod_t A[z_t, z_{t+1}]

EM: the E-step weighs every ordering by its posterior and accumulates expected
initial-state and transition counts, the M-step normalises them.

Applied here (our reading): each window of W = N + 1 consecutive detections is
one co-occurrence set (its distinct sensors).  NICO then throws the order away
(its model has none to use) and assumes one path per set, where a window
interleaves up to N agents' paths: a misspecified peer baseline on the same
windows, not a model of this data.  Identical sets are merged with their
multiplicity.  Orderings are enumerated exactly for sets of up to
``max_exact`` nodes (W <= 7 by default); larger sets use ``n_perm`` uniformly
drawn orderings with importance weights (NICO uses importance sampling for long
paths too; the uniform proposal is ours).  The graph is A > ``threshold``
(0.1, the Ch.3 convention, ours), symmetrised by default (``symmetric=True``:
i -> j when A[i, j] or A[j, i] is above it): a set and its reversed path have the
same likelihood up to pi, so the direction of an edge is not identified from
unordered sets, and EM settles on one orientation of each path (seen on data
from NICO's own model, tests/test_ordering_nico.py).  The Ch.4 graphs are
bidirectional, so the symmetrised graph is the fair comparison there.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["NicoFit", "window_sets", "nico_em", "nico_loglik_reference"]

NICO_THRESHOLD = 0.1


@dataclass
class NicoFit:
    pi: np.ndarray  # (V,)
    A: np.ndarray  # (V, V)
    loglik: list  # per iteration (exact sets; an estimate with sampled orderings)
    n_iter: int
    converged: bool
    threshold: float = NICO_THRESHOLD
    symmetric: bool = True

    def adjacency(self, threshold: float | None = None) -> np.ndarray:
        adj = self.A > (self.threshold if threshold is None else threshold)
        return adj | adj.T if self.symmetric else adj


def window_sets(seq, window: int, n_sensors: int) -> tuple[dict, int]:
    """{set size T: (sets (S, T) sorted node arrays, weight (S,))} of the distinct-sensor sets of the windows."""
    s = np.asarray(seq, np.int64)
    W = int(window)
    if s.size < W:
        raise ValueError(
            f"sequence: the window of W = {W} observations is longer than the sequence ({s.size} observations)"
        )
    win = np.sort(np.lib.stride_tricks.sliding_window_view(s, W), axis=1)
    dup = np.zeros_like(win, bool)
    dup[:, 1:] = win[:, 1:] == win[:, :-1]
    win = np.where(dup, n_sensors, win)  # repeats to a sentinel past every sensor
    win = np.sort(win, axis=1)
    u, cnt = np.unique(win, axis=0, return_counts=True)
    size = (u < n_sensors).sum(axis=1)
    out = {}
    for T in np.unique(size):
        m = size == T
        out[int(T)] = (u[m][:, :T].astype(np.int64), cnt[m].astype(np.float64))
    return out, int(win.shape[0])


def _orderings(T: int, max_exact: int, n_perm: int, rng) -> tuple[np.ndarray, float]:
    """(orderings (P, T), log of the count each stands for)."""
    if T <= max_exact:
        return np.array(list(itertools.permutations(range(T))), np.int64).reshape(-1, T), 0.0
    P = np.argsort(rng.random((n_perm, T)), axis=1)
    return P, math.lgamma(T + 1) - math.log(n_perm)


def _estep(groups, logpi, logA, V, orders):
    """Expected initial counts (V,), transition counts (V*V,), and the log likelihood."""
    c0 = np.zeros(V)
    cA = np.zeros(V * V)
    ll = 0.0
    for T, (sets, w) in groups.items():
        P, lscale = orders[T]
        paths = sets[:, P]  # (S, P, T)
        lp = logpi[paths[..., 0]]
        if T > 1:
            lp = lp + logA[paths[..., :-1], paths[..., 1:]].sum(-1)
        mx = lp.max(axis=1, keepdims=True)
        mx = np.where(np.isfinite(mx), mx, 0.0)
        p = np.exp(lp - mx)
        z = p.sum(axis=1, keepdims=True)
        ok = z[:, 0] > 0
        ll += float(np.sum(w[ok] * (np.log(z[ok, 0]) + mx[ok, 0] + lscale)))
        r = np.where(z > 0, p / np.where(z > 0, z, 1.0), 0.0) * w[:, None]  # (S, P)
        c0 += np.bincount(paths[..., 0].ravel(), weights=r.ravel(), minlength=V)
        if T > 1:
            e = paths[..., :-1] * V + paths[..., 1:]
            cA += np.bincount(e.ravel(), weights=np.repeat(r.ravel(), T - 1), minlength=V * V)
    return c0, cA, ll


def nico_em(
    seq,
    window: int,
    n_sensors: int,
    *,
    max_iter: int = 200,
    tol: float = 1e-4,
    max_exact: int = 7,
    n_perm: int = 2000,
    seed: int = 0,
    threshold: float = NICO_THRESHOLD,
    symmetric: bool = True,
) -> NicoFit:
    """Fit NICO's (pi, A) to the windows' co-occurrence sets by EM (module docstring)."""
    V = int(n_sensors)
    groups, _ = window_sets(seq, window, V)
    rng = np.random.default_rng(seed)
    orders = {T: _orderings(T, max_exact, n_perm, rng) for T in groups}
    pi = np.full(V, 1.0 / V)
    A = np.full((V, V), 1.0 / max(V - 1, 1))
    np.fill_diagonal(A, 0.0)
    hist, converged, it = [], False, 0
    with np.errstate(divide="ignore"):
        for it in range(1, int(max_iter) + 1):  # noqa: B007 -- read after the loop (iterations run)
            c0, cA, ll = _estep(groups, np.log(pi), np.log(A), V, orders)
            hist.append(ll)
            pi_new = c0 / c0.sum()
            cA = cA.reshape(V, V)
            rs = cA.sum(1, keepdims=True)
            A_new = np.where(rs > 0, cA / np.where(rs > 0, rs, 1.0), A)  # rows never left keep their values
            change = float(max(np.abs(A_new - A).max(), np.abs(pi_new - pi).max()))
            pi, A = pi_new, A_new
            if change < tol:
                converged = True
                break
    return NicoFit(pi, A, hist, it, converged, float(threshold), bool(symmetric))


def nico_loglik_reference(sets, pi, A) -> float:
    """Plain-Python log likelihood sum_x log sum_z pi[z_1] prod A[z_t, z_t+1] over a list of node sets (tests)."""
    total = 0.0
    for x in sets:
        p = 0.0
        for z in itertools.permutations(sorted(x)):
            q = pi[z[0]]
            for a, b in zip(z[:-1], z[1:]):
                q *= A[a, b]
            p += q
        total += math.log(p)
    return total
