"""What the Ch.4 ordering-only start saves the Ch.3 MCEM (thesis Ch.8 §2): one events set, both starts.

``compare_level_one`` runs ``infer_topology`` from the uniform start, from
``init_A="ordering"`` and from that A with its edges' delays (``init_mu="ordering"``;
same seed, same settings, same initial ownership) and
reports, for each, EM iterations, E-step proposals, sweeps, wall time and, with
the truth, the Hamming distance; the ordering estimate's own time is counted in
the warm run's wall time.  ``compare_level_two`` does the same for a Level Two
grid (totals over the cells; the selected cell and its errors).
"""

from __future__ import annotations

import time

import numpy as np

from ..em import infer_topology
from ..level2 import level_two
from ..metrics import THRESHOLD

__all__ = [
    "ordering_delays",
    "ordering_delays_reference",
    "run_facts",
    "compare_level_one",
    "compare_level_two",
    "paired",
]


def ordering_delays(times, seq, adjacency, n_agents: int, min_count: int = 3):
    """Delay estimates for the inferred edges, where the detections have times (ours, for the warm start).

    Every window of W = n_agents + 1 detections whose candidate list holds exactly one inferred edge i -> j
    is read as that transition (the list's one explanation under the inferred graph); the time between its
    two detections is a sample of the delay of i -> j (the first such pair of the window when the edge
    appears twice).  Returns (mu, sd, count), each (V, V): per edge the median and 1.4826 x the median
    absolute deviation of its samples (an outlier-robust mean and sd); nan where an edge has fewer than
    ``min_count`` samples (and everywhere off the inferred graph).
    """
    t = np.asarray(times, np.float64)
    s = np.asarray(seq, np.int64)
    adj = np.asarray(adjacency, bool)
    V = adj.shape[0]
    W = int(n_agents) + 1
    if t.shape != s.shape or s.size < W:
        raise ValueError(f"times and seq must have the same length >= W = {W}, got {t.shape} and {s.shape}")
    win = np.lib.stride_tricks.sliding_window_view(s, W)
    tw = np.lib.stride_tricks.sliding_window_view(t, W)
    a, b = np.triu_indices(W, k=1)
    src, dst = win[:, a], win[:, b]
    hit = adj[src, dst] & (src != dst)  # (K, Q) pairs that are inferred edges
    e = np.where(hit, src * V + dst, -1)
    # exactly one distinct inferred edge in the list
    lo = np.where(hit, e, np.iinfo(np.int64).max).min(axis=1)
    hi = e.max(axis=1)
    one = (hi >= 0) & (lo == hi)
    rows = np.flatnonzero(one)
    first = np.argmax(hit[rows], axis=1)  # the first pair (a, b) of the window that is the edge
    edge = e[rows, first]
    dt = tw[rows, b[first]] - tw[rows, a[first]]
    mu = np.full(V * V, np.nan)
    sd = np.full(V * V, np.nan)
    cnt = np.bincount(edge, minlength=V * V)
    order = np.argsort(edge, kind="stable")
    edge, dt = edge[order], dt[order]
    starts = np.searchsorted(edge, np.arange(V * V + 1))
    for k in np.flatnonzero(cnt >= int(min_count)):
        x = dt[starts[k] : starts[k + 1]]
        med = float(np.median(x))
        mu[k] = med
        sd[k] = 1.4826 * float(np.median(np.abs(x - med)))
    return mu.reshape(V, V), sd.reshape(V, V), cnt.reshape(V, V)


def ordering_delays_reference(times, seq, adjacency, n_agents: int, min_count: int = 3):
    """Plain-Python ``ordering_delays`` (tests)."""
    V = len(adjacency)
    W = n_agents + 1
    samples: dict = {}
    for w in range(len(seq) - W + 1):
        pairs = [(w + x, w + y) for x in range(W) for y in range(x + 1, W)]
        edges = [(p, q) for p, q in pairs if seq[p] != seq[q] and adjacency[seq[p]][seq[q]]]
        if len({(seq[p], seq[q]) for p, q in edges}) == 1:
            p, q = edges[0]
            samples.setdefault((seq[p], seq[q]), []).append(times[q] - times[p])
    mu = np.full((V, V), np.nan)
    sd = np.full((V, V), np.nan)
    cnt = np.zeros((V, V), int)
    for (i, j), x in samples.items():
        cnt[i, j] = len(x)
        if len(x) >= min_count:
            mu[i, j] = np.median(x)
            sd[i, j] = 1.4826 * np.median(np.abs(np.asarray(x) - np.median(x)))
    return mu, sd, cnt


def run_facts(res, true_graph=None) -> dict:
    """Iterations, proposals, sweeps, wall time, the iteration from which the thresholded graph stays as it
    ends (``iterations_to_final_graph``), and with a ``TrafficGraph`` the errors and the first iteration whose
    graph is the true one (``first_true_iteration``, None when none is) of a TopologyResult."""
    s = res.summary()
    out = {
        "n_iterations": int(res.n_iterations),
        "converged": bool(res.converged),
        "proposals": int(sum(h["proposals"] for h in res.history)),
        "total_sweeps": int(s["total_sweeps"]),
        "wall_time_s": float(res.wall_time_s),
        "n_edges": int(s["n_edges_inferred"]),
    }
    graphs = [np.asarray(h["A"])[: res.n_sensors, : res.n_sensors] > THRESHOLD for h in res.history]
    final = graphs[-1]
    # the first iteration from which the thresholded graph no longer changes
    k = len(graphs)
    while k > 1 and np.array_equal(graphs[k - 2], final):
        k -= 1
    out["iterations_to_final_graph"] = k
    if true_graph is not None:
        m = res.metrics(true_graph)
        out.update(
            hamming_edges=int(m["hamming_edges"]),
            hamming_per_edge=float(m["hamming_per_edge"]),
            err_a=float(m["err_a"]),
        )
        truth = true_graph.transition_matrix() > THRESHOLD
        hit = [i + 1 for i, g in enumerate(graphs) if np.array_equal(g, truth)]
        out["first_true_iteration"] = hit[0] if hit else None  # None: never the true graph
    return out


STARTS = {"cold": {}, "warm": {"init_A": "ordering"}, "warm_delays": {"init_A": "ordering", "init_mu": "ordering"}}


def compare_level_one(events, n_agents: int, ln_ssl: float, settings, seed: int = 0, true_graph=None) -> dict:
    """{"cold", "warm", "warm_delays": facts}: the uniform start, the ordering's A, and its A with its edges'
    delays (``ordering_delays``); the warm runs' wall time includes the ordering estimate."""
    out = {}
    for name, kw in STARTS.items():
        t0 = time.perf_counter()
        res = infer_topology(events, n_agents, ln_ssl, settings, seed, **kw)
        wall = time.perf_counter() - t0
        out[name] = run_facts(res, true_graph)
        if kw:
            out[name]["wall_time_s"] = max(out[name]["wall_time_s"], wall)
    return out


def compare_level_two(
    events, n_agents_grid, ln_ssl_grid, settings, seed: int = 0, true_graph=None, **level_two_kw
) -> dict:
    """{"cold": ..., "warm": ...}: totals over the grid's cells and the selected cell's facts."""
    out = {}
    for name, kw in STARTS.items():
        t0 = time.perf_counter()
        l2 = level_two(events, n_agents_grid, ln_ssl_grid, settings, seed, **kw, **level_two_kw)
        wall = time.perf_counter() - t0
        cells = [r for row in l2.results for r in row]
        facts = [run_facts(r) for r in cells]
        out[name] = {
            "total_iterations": int(sum(f["n_iterations"] for f in facts)),
            "total_proposals": int(sum(f["proposals"] for f in facts)),
            "total_sweeps": int(sum(f["total_sweeps"] for f in facts)),
            "converged_cells": int(sum(f["converged"] for f in facts)),
            "n_cells": len(cells),
            "wall_time_s": float(wall),
            "best_n_agents": l2.best_n_agents,
            "best_ln_ssl": l2.best_ln_ssl,
            "best": run_facts(l2.best, true_graph),
        }
    return out


def paired(values_cold, values_warm) -> dict:
    """Means, the mean paired difference warm - cold and its standard error."""
    c, w = np.asarray(values_cold, float), np.asarray(values_warm, float)
    d = w - c
    se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("nan")
    return {
        "cold_mean": float(c.mean()),
        "warm_mean": float(w.mean()),
        "diff_mean": float(d.mean()),
        "diff_se": se,
        "ratio": float(w.mean() / c.mean()) if c.mean() else float("nan"),
    }
