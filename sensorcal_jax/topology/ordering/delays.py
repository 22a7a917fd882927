"""Delays of the edges a Ch.4 ordering estimate infers, read from the detections' times (thesis Ch.8 §2).

The piece of the ordering-only warm start that the Ch.3 MCEM itself uses (``infer_topology(...,
init_mu="ordering")``); its own module because :mod:`.warm_start`, which compares the starts, runs the MCEM.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ordering_delays", "ordering_delays_reference"]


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
