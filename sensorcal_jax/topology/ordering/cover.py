"""Topology from the order of detections alone (thesis Ch.4 §3): sliding windows, set cover, tally.

The input is the sequence ``o`` (n,) of sensor indices in arrival order, no times.
With ``N`` assumed agents, every window of ``W = N + 1`` consecutive observations
holds two observations of one agent (pigeonhole), so one of its ordered pairs
``(o_a -> o_b), a < b`` is a true edge (Lemma 3).  Its *candidate list* is the set
of those pairs; the smallest edge set meeting every list is a set cover (§3):

* ``greedy_cover``: §3.1, repeatedly take the edge in the most unexplained lists;
* ``tally`` + ``threshold_edges``: §3.2, edges in more lists than ``T = mu``;
* ``exact_cover``: the minimum cover by integer programming (``scipy.optimize.milp``), the oracle;
* ``min_cover`` (ours): the pruned greedy cover, replaced by the integer program's cover when that is
  smaller within a time limit (the method a user runs: it never fails on a hard instance).

Readings of the thesis (ours, documented):

* windows: every full window, positions ``0 .. n - W`` (``K = n - W + 1``; the
  thesis writes ``K = |O| - W``);
* a pair of the same sensor (``o_a == o_b``) is a candidate only with
  ``self_loops=True``: without self-loops (Theorem 2 (v)) it cannot be the
  agent's transition Lemma 3 guarantees.  A window whose every pair is a
  self-pair (``AAAA``) then has an empty list; it is dropped and counted
  (``CandidateLists.n_empty``);
* a list is a *set*: an edge seen twice in one window counts once, in the greedy
  counts and in the tally (the tally is the greedy's initial count);
* the threshold: ``T = mu = K Q / |E|``, the thesis' definition (the mean tally
  of a fully connected graph, ``Q = W (W - 1) / 2`` pairs per window, ``|E| =
  V (V - 1)`` directed edges), ``mu_reading="derived"``, the default.  The
  closed form the thesis prints, ``(|O| - W)(W - 1) W / (V (V - 1))``, is twice
  that (the 1/2 of Q is lost); it is ``mu_reading="printed"``.  We switched the
  default to the definition after seeing the printed value select no edge at
  all on the Fig. 4.4 graphs (10 nodes, 4 agents, 10^4 observations: every true
  edge's tally is below it); both are reported in docs/results_ch4.md;
* greedy ties go to the smallest edge id ``i * V + j``.

Windows with the same ordered content have the same list; they are merged
(``np.unique`` over the windows) and carry their multiplicity as a weight, which
leaves the greedy choice, the tally and the exact cover unchanged.
"""

from __future__ import annotations

import numbers
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse import csr_matrix

__all__ = [
    "CandidateLists",
    "as_sequence",
    "candidate_lists",
    "tally",
    "threshold_mu",
    "threshold_edges",
    "greedy_cover",
    "prune_cover",
    "exact_cover",
    "min_cover",
    "edges_to_adjacency",
    "covers_all",
]


def _int_at_least(name, v, lo) -> int:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (numbers.Integral, np.integer)) or v < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


def as_sequence(seq, n_sensors: int | None = None, where: str = "sequence") -> tuple[np.ndarray, int]:
    """``seq`` as an int64 (n,) array of sensor indices and the number of sensors V (default max + 1)."""
    s = np.asarray(seq)
    if s.ndim != 1:
        raise ValueError(f"{where}: must be 1-d, got shape {s.shape}")
    if s.size == 0:
        raise ValueError(f"{where}: no observations")
    if not np.issubdtype(s.dtype, np.integer):
        raise ValueError(f"{where}: sensor indices must be integers, got dtype {s.dtype}")
    s = s.astype(np.int64)
    if s.min() < 0:
        raise ValueError(f"{where}: sensor indices must be >= 0 (observation {int(np.argmin(s))} is {int(s.min())})")
    V = int(s.max()) + 1 if n_sensors is None else _int_at_least("n_sensors", n_sensors, 1)
    if s.max() >= V:
        raise ValueError(f"{where}: sensor index {int(s.max())} outside 0..{V - 1}")
    return s, V


@dataclass(frozen=True)
class CandidateLists:
    """The distinct windows' candidate lists.

    ``edges`` (U, Q) int64: edge ids ``i * V + j`` of each list, each at most once,
    padded with -1; ``weight`` (U,) int64: how many windows gave the list;
    ``n_windows`` = K; ``n_empty``: windows with no candidate (dropped)."""

    edges: np.ndarray
    weight: np.ndarray
    n_sensors: int
    window: int
    self_loops: bool
    n_windows: int
    n_empty: int

    @property
    def n_lists(self) -> int:
        return int(self.edges.shape[0])

    @property
    def n_edge_ids(self) -> int:
        return self.n_sensors * self.n_sensors


def _window_pairs(W: int):
    a, b = np.triu_indices(W, k=1)
    return a, b


def _unique_windows(seq: np.ndarray, V: int, W: int):
    """(distinct windows (U, W), multiplicity (U,)) of the K = n - W + 1 full windows."""
    win = np.lib.stride_tricks.sliding_window_view(seq, W)
    if V**W < 2**62:
        key = np.zeros(win.shape[0], np.int64)
        for a in range(W):
            key = key * V + win[:, a]
        uk, cnt = np.unique(key, return_counts=True)
        out = np.empty((uk.size, W), np.int64)
        r = uk.copy()
        for a in range(W - 1, -1, -1):
            out[:, a] = r % V
            r //= V
        return out, cnt.astype(np.int64)
    u, cnt = np.unique(win, axis=0, return_counts=True)
    return u.astype(np.int64), cnt.astype(np.int64)


def candidate_lists(seq, n_agents: int, n_sensors: int | None = None, self_loops: bool = False) -> CandidateLists:
    """The candidate lists of the windows of ``W = n_agents + 1`` observations (module docstring)."""
    s, V = as_sequence(seq, n_sensors)
    N = _int_at_least("n_agents", n_agents, 1)
    W = N + 1
    if s.size < W:
        raise ValueError(
            f"sequence: the window of W = n_agents + 1 = {W} observations is longer than the "
            f"sequence ({s.size} observations)"
        )
    win, cnt = _unique_windows(s, V, W)
    a, b = _window_pairs(W)
    src, dst = win[:, a], win[:, b]
    e = src * V + dst  # (U, Q)
    if not self_loops:
        e = np.where(src == dst, -1, e)
    # each edge at most once per list: sort each row, blank repeats
    e = np.sort(e, axis=1)
    if e.shape[1] > 1:
        dup = np.zeros_like(e, bool)
        dup[:, 1:] = e[:, 1:] == e[:, :-1]
        e = np.where(dup, -1, e)
        e = np.sort(e, axis=1)[:, ::-1]  # valid ids first, -1 padding last
    empty = e[:, 0] < 0
    n_empty = int(cnt[empty].sum())
    e, cnt = np.ascontiguousarray(e[~empty]), cnt[~empty]
    return CandidateLists(e, cnt, V, W, bool(self_loops), int(s.size - W + 1), n_empty)


def tally(lists: CandidateLists) -> np.ndarray:
    """(V, V) int64: in how many windows' lists each directed edge i -> j appears (§3.2)."""
    e = lists.edges.ravel()
    w = np.repeat(lists.weight, lists.edges.shape[1])
    ok = e >= 0
    t = np.bincount(e[ok], weights=w[ok], minlength=lists.n_edge_ids)
    return np.rint(t).astype(np.int64).reshape(lists.n_sensors, lists.n_sensors)


def threshold_mu(n_observations: int, window: int, n_sensors: int, reading: str = "derived") -> float:
    """The threshold T = mu of §3.2 (module docstring for the two readings)."""
    n, W, V = int(n_observations), int(window), int(n_sensors)
    if V < 2:
        raise ValueError(f"n_sensors must be >= 2 for the threshold, got {V}")
    printed = (n - W) * (W - 1) * W / (V * (V - 1))
    if reading == "printed":
        return float(printed)
    if reading == "derived":
        return float(printed / 2)
    raise ValueError(f"mu_reading must be 'printed' or 'derived', got {reading!r}")


def threshold_edges(counts, T: float) -> np.ndarray:
    """(V, V) bool: the edges with tally > T."""
    return np.asarray(counts) > T


def greedy_cover(lists: CandidateLists) -> tuple[np.ndarray, np.ndarray]:
    """§3.1: (chosen edge ids in the order taken, windows newly explained by each).

    Vectorised: the counts are a weighted ``bincount``; an edge-to-list index
    (a stable sort of the flat edge ids) finds the lists each pick explains, and
    their edges' counts drop by their weights.  Every list is explained once, so
    the whole run touches each (list, edge) entry a constant number of times."""
    E = lists.n_edge_ids
    U, Q = lists.edges.shape
    flat = lists.edges.ravel()
    ok = flat >= 0
    ids = np.where(ok, flat, E)  # padding to a sentinel bin
    w_flat = np.repeat(lists.weight, Q)
    counts = np.bincount(ids, weights=w_flat, minlength=E + 1).astype(np.int64)
    counts[E] = 0
    order = np.argsort(ids, kind="stable")
    starts = np.searchsorted(ids[order], np.arange(E + 2))
    alive = np.ones(U, bool)
    chosen, gains = [], []
    while True:
        e = int(np.argmax(counts[:E]))
        g = int(counts[e])
        if g <= 0:
            break
        rows = order[starts[e] : starts[e + 1]] // Q
        rows = rows[alive[rows]]
        alive[rows] = False
        sub = lists.edges[rows]
        counts -= np.bincount(
            np.where(sub >= 0, sub, E).ravel(), weights=np.repeat(lists.weight[rows], Q), minlength=E + 1
        ).astype(np.int64)
        counts[E] = 0
        chosen.append(e)
        gains.append(g)
    return np.asarray(chosen, np.int64), np.asarray(gains, np.int64)


def prune_cover(lists: CandidateLists, edge_ids) -> np.ndarray:
    """Drop redundant edges from a cover (not in the thesis; ours): in reverse order of ``edge_ids`` (the
    greedy's last picks first), an edge goes when every list it covers holds another kept edge.  The
    result (in the given order) still covers every list the input covered."""
    ids = [int(e) for e in edge_ids]
    E = lists.n_edge_ids
    keep = np.zeros(E + 1, bool)
    keep[ids] = True
    e = np.where(lists.edges >= 0, lists.edges, E)
    n_cov = keep[e].sum(axis=1)
    for x in reversed(ids):
        rows = np.flatnonzero((e == x).any(axis=1))
        if rows.size and np.all(n_cov[rows] >= 2):
            keep[x] = False
            n_cov[rows] -= 1
        elif not rows.size:
            keep[x] = False
    return np.asarray([x for x in ids if keep[x]], np.int64)


def covers_all(lists: CandidateLists, edge_ids) -> bool:
    """True when every list holds at least one of ``edge_ids``."""
    pick = np.zeros(lists.n_edge_ids + 1, bool)
    pick[np.asarray(edge_ids, np.int64)] = True
    e = np.where(lists.edges >= 0, lists.edges, lists.n_edge_ids)
    return bool(np.all(pick[e].any(axis=1)))


def _cover_program(lists: CandidateLists, time_limit: float):
    """(edge ids the lists use, scipy's milp result) of the minimum-cover integer program: one 0/1 column per
    edge id in some list, one row per distinct list (>= 1 of its edges), minimise the number of edges."""
    used = np.unique(lists.edges[lists.edges >= 0])
    if used.size == 0:
        return used, None
    col = np.searchsorted(used, lists.edges)
    r, c = np.nonzero(lists.edges >= 0)
    A = csr_matrix((np.ones(r.size), (r, col[r, c])), shape=(lists.n_lists, used.size))
    res = milp(
        c=np.ones(used.size),
        constraints=LinearConstraint(A, lb=1, ub=np.inf),
        integrality=np.ones(used.size),
        bounds=Bounds(0, 1),
        options={"time_limit": float(time_limit)},
    )
    return used, res


def exact_cover(lists: CandidateLists, time_limit: float = 60.0) -> np.ndarray:
    """A minimum set cover (sorted edge ids) by integer programming (the oracle).

    RuntimeError when the solver does not prove optimality within ``time_limit`` seconds (:func:`min_cover`
    is the method that never fails: it keeps the best cover it has)."""
    used, res = _cover_program(lists, time_limit)
    if res is None:
        return used
    if res.status != 0 or res.x is None:
        raise RuntimeError(f"exact_cover: milp did not prove an optimum ({res.message})")
    return used[np.rint(res.x) > 0.5]


def min_cover(lists: CandidateLists, time_limit: float = 10.0) -> tuple[np.ndarray, dict]:
    """The smallest cover found within ``time_limit`` seconds (ours, not the thesis'): the greedy cover less its
    redundant edges (:func:`prune_cover`) is the incumbent, the integer program of :func:`exact_cover` (HiGHS,
    ``scipy.optimize.milp``) replaces it when it returns a smaller feasible cover, proven minimal or the best
    one HiGHS holds when the time runs out.

    Returns (sorted edge ids, info): ``optimal`` (the program proved the cover minimal), ``greedy_size`` (the
    pruned greedy cover's size), ``size``, ``status`` (HiGHS' message), ``time_s``."""
    if not (isinstance(time_limit, numbers.Real) and np.isfinite(time_limit) and time_limit > 0):
        raise ValueError(f"time_limit must be a positive number of seconds, got {time_limit!r}")
    t0 = time.perf_counter()
    order, _ = greedy_cover(lists)
    best = pruned = np.sort(prune_cover(lists, order))
    used, res = _cover_program(lists, time_limit)
    optimal, status = res is None, "no candidate lists" if res is None else str(res.message)
    if res is not None and res.x is not None:
        x = used[np.rint(res.x) > 0.5]
        if covers_all(lists, x) and x.size <= best.size:
            best, optimal = x, res.status == 0
    info = dict(optimal=bool(optimal), greedy_size=int(pruned.size), size=int(best.size))
    info.update(status=status, time_s=time.perf_counter() - t0)
    return best, info


def edges_to_adjacency(edge_ids, n_sensors: int) -> np.ndarray:
    """(V, V) bool adjacency of edge ids ``i * V + j``."""
    adj = np.zeros(n_sensors * n_sensors, bool)
    adj[np.asarray(edge_ids, np.int64)] = True
    return adj.reshape(n_sensors, n_sensors)
