"""Wall time of the Ch.4 solvers on one long simulated sequence (issue target: the greedy on 10^6
observations, 20 nodes, N = 4 in under 10 s on 2 cores; NICO beside it).

Each method's time is the whole ``order_topology`` call at the given N (windows, merging, lists, the
solver), the best of ``repeats``; the simulation is timed apart and not counted.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["bench_ordering"]


def bench_ordering(
    n_observations: int = 1_000_000,
    n_nodes: int = 20,
    n_edges: int = 40,
    n_agents: int = 4,
    methods=("greedy", "threshold", "nico"),
    repeats: int = 3,
    seed: int = 0,
) -> dict:
    from sensorcal_jax.sim.planar_graphs import random_planar_graph
    from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic
    from sensorcal_jax.topology.ordering.infer import order_topology

    rng = np.random.default_rng(seed)
    pos, und = random_planar_graph(int(n_nodes), n_edges=int(n_edges), rng=rng, area=100.0)
    g = graph_from_undirected(pos, und)
    t0 = time.perf_counter()
    tr = simulate_traffic(g, int(n_agents), int(n_observations), rng=rng)
    out = {
        "n_observations": int(n_observations),
        "n_nodes": int(n_nodes),
        "n_edges": int(n_edges),
        "n_directed_edges": int(g.n_edges),
        "n_agents": int(n_agents),
        "simulate_s": time.perf_counter() - t0,
        "methods": {},
    }
    seq = np.asarray(tr.sensor, np.int64)
    for m in methods:
        times, r = [], None
        for _ in range(int(repeats) if m != "nico" else 1):
            t1 = time.perf_counter()
            r = order_topology(seq, int(n_agents), method=m)
            times.append(time.perf_counter() - t1)
        ent = {
            "best_s": float(min(times)),
            "times_s": times,
            "hamming": r.hamming(g),
            "n_edges": r.n_edges,
            "n_distinct_lists": r.n_lists,
        }
        if r.nico is not None:
            ent.update(nico_iterations=int(r.nico.n_iter), nico_converged=bool(r.nico.converged))
        out["methods"][m] = ent
    return out
