"""What the Ch.4 ordering-only start saves the Ch.3 MCEM (thesis Ch.8 §2): one events set, both starts.

``compare_level_one`` runs ``infer_topology`` from the uniform start, from
``init_A="ordering"`` and from that A with its edges' delays (``init_mu="ordering"``;
same seed, same settings, same initial ownership) and
reports, for each, EM iterations, E-step proposals, sweeps, wall time and, with
the truth, the Hamming distance; the ordering estimate's own time is counted in
the warm run's wall time.  ``compare_level_two`` does the same for a Level Two
grid (totals over the cells; the selected cell and its errors).  The edges' delay estimates the warm start
uses are :mod:`.delays` (re-exported here).
"""

from __future__ import annotations

import time

import numpy as np

from ..em import infer_topology
from ..level2 import level_two
from ..metrics import THRESHOLD
from .delays import ordering_delays, ordering_delays_reference

__all__ = [
    "ordering_delays",
    "ordering_delays_reference",
    "run_facts",
    "compare_level_one",
    "compare_level_two",
    "paired",
]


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
