"""Thesis Table 3.1: the effect of K (samples per E-step) on error and on the total number of samples.

    python -m experiments.table3_1 [--out DIR] [--graphs G] [--seed S] [--k 3 20 40] [--agents 4 10]

For each number of agents and each K, ``experiments.topology`` runs Level One (true N given,
ln SSL = -10, n_swap = 4 as in configs/topology/fig3_8.yaml, max_iter 50) on the same G simulated
graphs: 12 nodes, 48 directed edges (edge_ratio 2.0), 4000 noise-free observations (the set-up of the
thesis' Fig. 3.13, which Table 3.1 summarises; the table's caption says "24 edges": 24 undirected =
48 directed).  Reported per cell, averaged over the graphs: Err_A (thesis §4.1), Err_D (our delay
error: mean squared error of the mean delay over the true edges, ``topology.metrics.delay_error``),
Hamming per edge, the fraction of perfect graphs, EM iterations, and "total samples" = every sweep of
the ownership vector drawn until convergence, burn-in included (``TopologyResult.summary()
["total_sweeps"]``; the thesis' column counts samples the same way, as far as its text says).

Writes DIR/table3_1.json (and each cell's driver output under DIR/N<agents>_K<K>/) and prints the table.
"""

from __future__ import annotations

import json
import os
import sys
import time

from experiments import topology as T
from experiments._scripts import script_parser
from sensorcal_jax.runs.config import enable_compile_cache, json_default

THESIS = {  # Table 3.1: K -> (Err_A, Err_D, total samples), 4 agents and 10 agents
    4: {3: (0.187, 0.592, 70.5), 20: (0.141, 0.593, 179.1), 40: (0.121, 0.454, 314.3)},
    10: {3: (0.555, 3.470, 221.4), 20: (0.399, 2.747, 424.8), 40: (0.381, 3.011, 630.4)},
}


def cell_config(n_agents: int, K: int, graphs: int, seed: int) -> dict:
    raw = {
        "name": f"table3_1_N{n_agents}_K{K}",
        "seed": seed,
        "trials": graphs,
        "data": {"n_nodes": 12, "edge_ratio": 2.0, "n_agents": n_agents, "n_observations": 4000},
        "inference": {"n_agents": n_agents, "ln_ssl": -10.0, "K": K, "max_iter": 50, "n_swap": 4},
        "output": {"plots": False},
    }
    return T.resolve_config(raw)


def main(argv=None):
    ap = script_parser("table3_1", __doc__)
    ap.add_argument("--out", default="runs/table3_1")
    ap.add_argument("--graphs", type=int, default=10, help="graphs per cell (thesis: 10)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--k", type=int, nargs="+", default=[3, 20, 40])
    ap.add_argument("--agents", type=int, nargs="+", default=[4, 10])
    args = ap.parse_args(argv)
    if args.graphs < 1 or any(k < 1 for k in args.k) or any(a < 1 for a in args.agents):
        ap.error("--graphs, --k and --agents must be positive")
    enable_compile_cache()
    os.makedirs(args.out, exist_ok=True)
    rows = []
    t0 = time.perf_counter()
    for a in args.agents:
        for K in args.k:
            cfg = cell_config(a, K, args.graphs, args.seed)
            s = T.run(cfg, os.path.join(args.out, f"N{a}_K{K}"), progress=False)
            g = s["aggregate"]
            row = {
                "n_agents": a,
                "K": K,
                "graphs": args.graphs,
                "err_a": g["mean_err_a"],
                "err_d": g.get("mean_delay_mse", float("nan")),
                "total_samples": g["mean_total_sweeps"],
                "hamming_per_edge": g["mean_hamming_per_edge"],
                "perfect_fraction": g["perfect_fraction"],
                "iterations": g["mean_iterations"],
                "runtime_s_mean": g["runtime_s_mean"],
                "thesis": dict(zip(("err_a", "err_d", "total_samples"), THESIS.get(a, {}).get(K, (None,) * 3))),
            }
            rows.append(row)
            print(
                f"N={a:2d} K={K:3d}: Err_A {row['err_a']:.3f}  Err_D {row['err_d']:.3f}  total samples "
                f"{row['total_samples']:.1f}  Hamming {row['hamming_per_edge']:.4f}  perfect "
                f"{row['perfect_fraction']:.2f}  iterations {row['iterations']:.1f}  "
                f"{row['runtime_s_mean']:.1f} s/graph",
                flush=True,
            )
    out = {"rows": rows, "wall_time_s": time.perf_counter() - t0, "graphs": args.graphs, "seed": args.seed}
    with open(os.path.join(args.out, "table3_1.json"), "w") as f:
        json.dump(out, f, indent=1, default=json_default)
    print(f"wrote {os.path.join(args.out, 'table3_1.json')} ({out['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
