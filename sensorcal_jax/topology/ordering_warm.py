"""What the Ch.4 ordering-only start saves the Ch.3 MCEM (thesis Ch.8 §2): one events set, both starts.

``compare_level_one`` runs ``infer_topology`` from the uniform start and from
``init_A="ordering"`` (same seed, same settings, same initial ownership) and
reports, for each, EM iterations, E-step proposals, sweeps, wall time and, with
the truth, the Hamming distance; the ordering estimate's own time is counted in
the warm run's wall time.  ``compare_level_two`` does the same for a Level Two
grid (totals over the cells; the selected cell and its errors).
"""
from __future__ import annotations

import time

import numpy as np

from .em import infer_topology
from .level2 import level_two

__all__ = ["run_facts", "compare_level_one", "compare_level_two"]


def run_facts(res, true_graph=None) -> dict:
    """Iterations, proposals, sweeps, wall time (and errors against a ``TrafficGraph``) of a TopologyResult."""
    s = res.summary()
    out = {"n_iterations": int(res.n_iterations), "converged": bool(res.converged),
           "proposals": int(sum(h["proposals"] for h in res.history)), "total_sweeps": int(s["total_sweeps"]),
           "wall_time_s": float(res.wall_time_s), "n_edges": int(s["n_edges_inferred"])}
    if true_graph is not None:
        m = res.metrics(true_graph)
        out.update(hamming_edges=int(m["hamming_edges"]), hamming_per_edge=float(m["hamming_per_edge"]),
                   err_a=float(m["err_a"]))
    return out


def compare_level_one(events, n_agents: int, ln_ssl: float, settings, seed: int = 0, true_graph=None) -> dict:
    """{"cold": facts, "warm": facts} of the uniform and the ordering-started Level-One runs."""
    cold = infer_topology(events, n_agents, ln_ssl, settings, seed)
    t0 = time.perf_counter()
    warm = infer_topology(events, n_agents, ln_ssl, settings, seed, init_A="ordering")
    wall = time.perf_counter() - t0
    out = {"cold": run_facts(cold, true_graph), "warm": run_facts(warm, true_graph)}
    out["warm"]["wall_time_s"] = max(out["warm"]["wall_time_s"], wall)  # the ordering estimate included
    return out


def compare_level_two(events, n_agents_grid, ln_ssl_grid, settings, seed: int = 0, true_graph=None,
                      **level_two_kw) -> dict:
    """{"cold": ..., "warm": ...}: totals over the grid's cells and the selected cell's facts."""
    out = {}
    for name, init in (("cold", None), ("warm", "ordering")):
        t0 = time.perf_counter()
        l2 = level_two(events, n_agents_grid, ln_ssl_grid, settings, seed, init_A=init, **level_two_kw)
        wall = time.perf_counter() - t0
        cells = [r for row in l2.results for r in row]
        facts = [run_facts(r) for r in cells]
        out[name] = {"total_iterations": int(sum(f["n_iterations"] for f in facts)),
                     "total_proposals": int(sum(f["proposals"] for f in facts)),
                     "total_sweeps": int(sum(f["total_sweeps"] for f in facts)),
                     "converged_cells": int(sum(f["converged"] for f in facts)), "n_cells": len(cells),
                     "wall_time_s": float(wall), "best_n_agents": l2.best_n_agents, "best_ln_ssl": l2.best_ln_ssl,
                     "best": run_facts(l2.best, true_graph)}
    return out


def paired(values_cold, values_warm) -> dict:
    """Means, the mean paired difference warm - cold and its standard error."""
    c, w = np.asarray(values_cold, float), np.asarray(values_warm, float)
    d = w - c
    se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("nan")
    return {"cold_mean": float(c.mean()), "warm_mean": float(w.mean()), "diff_mean": float(d.mean()),
            "diff_se": se, "ratio": float(w.mean() / c.mean()) if c.mean() else float("nan")}
