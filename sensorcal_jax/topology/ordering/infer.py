"""Ch.4 entry point: ``order_topology`` (one N, or the search over N), returning an ``OrderingResult``.

    from sensorcal_jax.topology.ordering.infer import order_topology
    r = order_topology("events.csv")              # N searched; a time,sensor or sensor-only CSV
    r = order_topology(seq, n_agents=4, method="threshold")
    r.summary(); r.plot(); r.graph                # networkx DiGraph, edge attribute ``tally``

Methods: ``greedy`` (§3.1), ``threshold`` (§3.2, T = mu), ``exact`` (minimum cover by
integer programming; the oracle: an error when it proves nothing within its time limit),
``min_cover`` (ours: the pruned greedy cover, replaced by the integer program's smaller cover within
``cover_time_limit`` seconds, ``ordering.min_cover``; the method to run on real data), ``nico`` (the
co-occurrence EM of Rabbat, Figueiredo & Nowak on the windows' node sets, ``nico``), ``greedy_prune``
(ours, not the thesis': the greedy cover less its redundant edges, ``ordering.prune_cover``).

The search over N (Theorem 3, §2: "run the algorithm for larger and larger values
of N until the graph that is computed stops decreasing in size"), N = 1, 2, ...:

* ``rule="stop"`` (the thesis'): the chosen N is the first whose graph has no more
  than ``tol`` edges more than the graph of N + 1 (``tol = 0``: the size stopped
  decreasing).  The curve holds every N tried, up to the chosen N + 1
  (``full_curve=True``: up to ``n_max``).  If the size still decreases at ``n_max``
  the chosen N is ``n_max`` and ``search_stopped`` is False.  With finite data it
  rarely stops: a longer window always has more candidates per list, so the
  cover keeps shrinking past the true N, one edge or a few per step (measured,
  docs/results_ch4.md);
* ``rule="knee"`` (ours): the curve to ``n_max``, and the N that ends its largest
  drop, ``argmax_N (|G_{N-1}| - |G_N|)`` (ties: the smaller N).  Reading: below
  the true N the windows cannot hold both ends of an agent's transition, and the
  cover must add an edge for every interleaving; at the true N it becomes the
  smallest consistent graph (Lemma 2), and beyond it shrinks only by what finite
  data leaves unexplained.
"""

from __future__ import annotations

import os
import time

import numpy as np

from ...io.ordering import load_order
from .cover import (
    _int_at_least,
    as_sequence,
    candidate_lists,
    edges_to_adjacency,
    exact_cover,
    greedy_cover,
    min_cover,
    prune_cover,
    tally,
    threshold_edges,
    threshold_mu,
)
from .nico import nico_em
from .result import OrderingResult

__all__ = ["METHODS", "as_order", "graph_at", "order_topology"]

METHODS = ("greedy", "threshold", "exact", "nico", "greedy_prune", "min_cover")


def as_order(data, labels=None) -> tuple[np.ndarray, tuple[str, ...]]:
    """(sensor index sequence in arrival order, labels) from: a CSV path (``io.ordering.load_order``); an
    ``Events`` or ``Traffic`` (times only order the rows); an integer sequence; or a sequence of labels."""
    if isinstance(data, (str, os.PathLike)):
        o = load_order(data)
        return o.sensor, o.labels
    if hasattr(data, "sensor") and hasattr(data, "labels"):  # Events / OrderData: already in order
        return np.asarray(data.sensor, np.int64), tuple(data.labels)
    if hasattr(data, "sensor") and hasattr(data, "graph"):  # Traffic (time-sorted)
        s = np.asarray(data.sensor, np.int64)
        return s, tuple(labels) if labels is not None else tuple(str(i) for i in range(data.graph.n_nodes))
    arr = np.asarray(data)
    if arr.ndim == 1 and arr.size and arr.dtype.kind in "USO":
        labs = tuple(labels) if labels is not None else tuple(sorted({str(x) for x in arr}))
        index = {lab: i for i, lab in enumerate(labs)}
        unknown = sorted({str(x) for x in arr} - set(index))
        if unknown:
            raise ValueError(f"sequence: unknown sensor labels {unknown[:5]}")
        return np.array([index[str(x)] for x in arr], np.int64), labs
    s, V = as_sequence(arr, None if labels is None else len(labels))
    return s, tuple(labels) if labels is not None else tuple(str(i) for i in range(V))


def graph_at(
    seq,
    n_agents: int,
    n_sensors: int,
    method: str = "greedy",
    self_loops: bool = False,
    mu_reading: str = "derived",
    nico_settings: dict | None = None,
    cover_time_limit: float = 10.0,
) -> dict:
    """One N: {adjacency (V, V) bool, tally (V, V), order, gains, threshold, n_windows, n_empty, extra}."""
    lists = candidate_lists(seq, n_agents, n_sensors, self_loops)
    t = tally(lists)
    out = {
        "tally": t,
        "order": None,
        "gains": None,
        "threshold": None,
        "n_windows": lists.n_windows,
        "n_empty": lists.n_empty,
        "n_lists": lists.n_lists,
        "extra": {},
    }
    if method in ("greedy", "greedy_prune"):
        order, gains = greedy_cover(lists)
        if method == "greedy_prune":
            kept = set(prune_cover(lists, order).tolist())
            gains = np.array([g for e, g in zip(order, gains) if int(e) in kept], np.int64)
            order = np.array([e for e in order if int(e) in kept], np.int64)
        out.update(adjacency=edges_to_adjacency(order, n_sensors), order=order, gains=gains)
    elif method == "threshold":
        T = threshold_mu(len(seq), lists.window, n_sensors, mu_reading)
        out.update(adjacency=threshold_edges(t, T), threshold=T)
    elif method == "exact":
        out.update(adjacency=edges_to_adjacency(exact_cover(lists), n_sensors))
    elif method == "min_cover":
        ids, info = min_cover(lists, cover_time_limit)
        out.update(adjacency=edges_to_adjacency(ids, n_sensors), extra={"cover": info})
    elif method == "nico":
        fit = nico_em(seq, n_agents + 1, n_sensors, **(nico_settings or {}))
        adj = fit.adjacency()
        if not self_loops:
            np.fill_diagonal(adj, False)
        out.update(adjacency=adj, extra={"nico": fit})
    else:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    return out


def order_topology(
    data,
    n_agents: int | None = None,
    *,
    method: str = "greedy",
    self_loops: bool = False,
    n_max: int = 10,
    tol: int = 0,
    full_curve: bool = False,
    rule: str = "stop",
    mu_reading: str = "derived",
    labels=None,
    positions=None,
    nico_settings: dict | None = None,
    cover_time_limit: float = 10.0,
) -> OrderingResult:
    """The smallest graph consistent with the order of the detections (Ch.4); module docstring."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if rule not in ("stop", "knee"):
        raise ValueError(f"rule must be 'stop' or 'knee', got {rule!r}")
    if mu_reading not in ("printed", "derived"):
        raise ValueError(f"mu_reading must be 'printed' or 'derived', got {mu_reading!r}")
    seq, labs = as_order(data, labels)
    V = len(labs)
    if V < 2:
        raise ValueError(f"sequence: only {V} distinct sensor(s) ({list(labs)}); topology needs at least 2")
    if positions is not None:
        positions = np.asarray(positions, float)
        if positions.shape != (V, 2):
            raise ValueError(f"positions must have shape ({V}, 2), got {positions.shape}")
    kw = dict(method=method, self_loops=bool(self_loops), mu_reading=mu_reading, nico_settings=nico_settings)
    kw.update(cover_time_limit=cover_time_limit)
    t0 = time.perf_counter()
    curve, graphs = [], {}

    def run(N):
        t1 = time.perf_counter()
        g = graph_at(seq, N, V, **kw)
        graphs[N] = g
        curve.append({"n_agents": N, "n_edges": int(g["adjacency"].sum()), "seconds": time.perf_counter() - t1})
        return g

    if n_agents is not None:
        N = _int_at_least("n_agents", n_agents, 1)
        run(N)
        chosen, stopped = N, None
    else:
        n_max = _int_at_least("n_max", n_max, 1)
        tol = _int_at_least("tol", tol, 0)
        if len(seq) < 2:
            raise ValueError(f"sequence: {len(seq)} observation(s); the smallest window (N = 1) needs 2")
        top = min(n_max, len(seq) - 1)
        chosen, stopped = top, False
        run(1)
        for N in range(2, top + 1):
            run(N)
            if rule == "stop" and not stopped and curve[-2]["n_edges"] - curve[-1]["n_edges"] <= tol:
                chosen, stopped = N - 1, True
                if not full_curve:
                    break
        if rule == "knee":
            sizes = [c["n_edges"] for c in curve]
            drops = [sizes[k - 1] - sizes[k] for k in range(1, len(sizes))]
            chosen, stopped = (int(np.argmax(drops)) + 2, True) if drops else (1, True)
    g = graphs[chosen]
    return OrderingResult(
        labels=labs,
        n_agents=int(chosen),
        method=method,
        adjacency=g["adjacency"],
        tally=g["tally"],
        greedy_order=g["order"],
        greedy_gains=g["gains"],
        threshold=g["threshold"],
        n_observations=int(len(seq)),
        n_windows=int(g["n_windows"]),
        n_empty=int(g["n_empty"]),
        n_lists=int(g["n_lists"]),
        self_loops=bool(self_loops),
        searched=n_agents is None,
        search_stopped=stopped,
        curve=curve,
        wall_time_s=time.perf_counter() - t0,
        settings=dict(n_max=n_max, tol=tol, rule=rule, mu_reading=mu_reading, full_curve=bool(full_curve)),
        positions=positions,
        nico=g["extra"].get("nico"),
        cover=g["extra"].get("cover"),
    )
