"""Benchmark of the Ch.5 hot paths: hypothesis expansion and the embedded-isomorphism test.

    python -m experiments.bench_exploration [--out DIR] [--quick]

(a) Beam search throughput: model-steps per second (kept models x moves) of
    ``beam_search`` on LBE (p = 0.99) traces until edge coverage, random worlds
    of 10, 30 and 50 nodes (edge ratio 1.2 and 1.6), N = 100 and 1000.
(b) Isomorphism of a world with a random relabelling of itself (rotation
    lists also re-started at random slots), per test: our rooted-code test
    (``is_isomorphic``; O(E) per root, O(E^2) worst case), the same with the
    world's codes precomputed (``WorldMatcher.matches``: what the success test
    does for every kept model), the canonical form (min code over all darts),
    and networkx VF2 on the dart digraph (``dart_digraph``, the independent
    oracle of the tests).  Also plain-graph ``nx.is_isomorphic`` (ignores the
    embedding, so it answers a weaker question) for scale.

Writes ``DIR/bench_exploration.json`` and prints a table.  Timings are wall
clock on a shared machine: compare within one run only.
"""

from __future__ import annotations

import json
import os
import platform
import time

import numpy as np

from experiments._scripts import script_parser


def _time(fn, reps):
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t0) / reps


def bench_search(quick):
    from sensorcal_jax.exploration import LBE, beam_search, explore, random_world

    rows = []
    sizes = [(10, 1.6), (30, 1.2)] if quick else [(10, 1.2), (10, 1.6), (30, 1.2), (30, 1.6), (50, 1.2)]
    for n_nodes, ratio in sizes:
        for N in [100] if quick else [100, 1000]:
            steps = ms = wall = 0.0
            for t in range(2 if quick else 3):
                w = random_world(n_nodes, ratio, seed=t)
                ex = explore(w, LBE(0.99), rng=np.random.default_rng(t), max_steps=200_000)
                res = beam_search(*ex.trace, N)
                steps += ex.n_steps
                ms += sum(res.n_models)
                wall += res.runtime_s
            rows.append(
                {
                    "n_nodes": n_nodes,
                    "edge_ratio": ratio,
                    "n": N,
                    "moves": int(steps),
                    "model_steps": int(ms),
                    "wall_s": wall,
                    "model_steps_per_s": ms / wall,
                    "us_per_move": 1e6 * wall / steps,
                }
            )
    return rows


def bench_iso(quick):
    import networkx as nx

    from sensorcal_jax.exploration import (
        EmbeddedGraph,
        WorldMatcher,
        canonical_form,
        dart_digraph,
        is_isomorphic,
        random_world,
    )

    em = nx.algorithms.isomorphism.categorical_edge_match("kind", None)
    rows = []
    for n in [10, 30] if quick else [10, 30, 50, 100]:
        w = random_world(n, 1.6, seed=n)
        rng = np.random.default_rng(n)
        g = w.relabel(rng.permutation(w.n))
        g = EmbeddedGraph.from_rotation(
            [r[k:] + r[:k] for r, k in zip(g.rotation, (int(rng.integers(len(r))) for r in g.rotation))]
        )
        assert is_isomorphic(w, g)
        wm = WorldMatcher(w)
        reps = 20 if n <= 30 else 5
        t_ours = _time(lambda w=w, g=g: is_isomorphic(w, g), reps)
        t_match = _time(lambda wm=wm, g=g: wm.matches(g), reps * 10)
        t_setup = _time(lambda w=w: WorldMatcher(w), max(1, reps // 5))
        t_canon = _time(lambda g=g: canonical_form(g), max(1, reps // 5))
        dw, dg = dart_digraph(w), dart_digraph(g)
        t_vf2 = _time(lambda dw=dw, dg=dg: nx.is_isomorphic(dw, dg, edge_match=em), max(1, reps // 5))
        gw, gg = w.to_networkx(), g.to_networkx()
        t_plain = _time(lambda gw=gw, gg=gg: nx.is_isomorphic(gw, gg), max(1, reps // 5))
        rows.append(
            {
                "n_nodes": n,
                "n_edges": w.m,
                "ours_is_isomorphic_s": t_ours,
                "world_matcher_query_s": t_match,
                "world_matcher_setup_s": t_setup,
                "canonical_form_s": t_canon,
                "nx_vf2_dart_graph_s": t_vf2,
                "nx_plain_graph_iso_s": t_plain,
                "speedup_vs_vf2": t_vf2 / t_ours,
                "matcher_speedup_vs_vf2": t_vf2 / t_match,
            }
        )
    return rows


def main(argv=None):
    ap = script_parser("bench_exploration", __doc__)
    ap.add_argument("--out", default="runs/bench_exploration")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    # machine calibration: a trivial Python loop (load from other processes shows up here first)
    t0 = time.perf_counter()
    x, a = 0, list(range(100))
    for i in range(1_000_000):
        x += a[i % 100]
    loop_ns = (time.perf_counter() - t0) * 1e3
    print(f"calibration: trivial Python loop {loop_ns:.0f} ns/iteration (an idle modern core: ~30-50)")
    search = bench_search(args.quick)
    iso = bench_iso(args.quick)
    print("beam search (LBE p=0.99 until edge coverage)")
    print(f"{'nodes':>5} {'ratio':>5} {'N':>5} {'moves':>8} {'model-steps/s':>14} {'us/move':>9}")
    for r in search:
        print(
            f"{r['n_nodes']:5d} {r['edge_ratio']:5.1f} {r['n']:5d} {r['moves']:8d} {r['model_steps_per_s']:14.3g} "
            f"{r['us_per_move']:9.1f}"
        )
    print("\nembedded isomorphism, world vs random relabelling (seconds per test)")
    print(
        f"{'nodes':>5} {'edges':>5} {'ours':>9} {'matcher':>9} {'canonical':>9} {'nx VF2 darts':>12} "
        f"{'nx plain':>9} {'VF2/ours':>8}"
    )
    for r in iso:
        print(
            f"{r['n_nodes']:5d} {r['n_edges']:5d} {r['ours_is_isomorphic_s']:9.2e} {r['world_matcher_query_s']:9.2e} "
            f"{r['canonical_form_s']:9.2e} {r['nx_vf2_dart_graph_s']:12.2e} {r['nx_plain_graph_iso_s']:9.2e} "
            f"{r['speedup_vs_vf2']:8.1f}"
        )
    out = {
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "python_loop_ns_per_iteration": loop_ns,
            "loadavg": os.getloadavg(),
        },
        "search": search,
        "isomorphism": iso,
    }
    with open(os.path.join(args.out, "bench_exploration.json"), "w") as f:
        json.dump(out, f, indent=1)
    print(f"\nwrote {os.path.join(args.out, 'bench_exploration.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
