"""Level-One topology benchmark (thesis Ch.3): sampler throughput and Level-One runs.

    python -m experiments.bench_topology [--out DIR] [--graphs G] [--seed S] [--quick]
                                         [--skip-proposals] [--skip-level-one] [--skip-level-two]

Data: the Ch.3 §4.1 simulator on random planar graphs (connected sub-graphs of
a Delaunay triangulation, ``random_planar_graph``) with 12 nodes and 4 directed
edges per node (edge_ratio 2.0: 24 undirected = 48 directed edges, Fig. 3.8),
positions uniform in [0, 100]^2, mean transit time = edge length (speed 1), so
mean delays are ~35 with sd = sqrt(mean) ~ 6; 4 agents, 8000 noise-free
observations.

(a) Proposals per second, one run, same data, same target: theta is the
    M-step of the TRUE ownership (the operating point near convergence),
    ln_ssl = -10, truncated normal; both samplers start from the same uniform
    random ownership.  Our JAX blocked sampler (``topology.sampler``, AOT
    compiled, ``block_until_ready``) with 1 chain and with 8 chains in the
    trailing axis, vs the thesis' plain NumPy sampler
    (``topology.reference.NumpyOwnershipSampler``: sorted trajectories,
    bisection, pre-computed edge constants).  A proposal is one Metropolis
    test of an observation exchange (skipped candidates of the blocked steps
    are NOT counted).  The machine is shared, so the phases are interleaved
    (segments round-robin).
(b) Level-One runs (``infer_topology``, K = 20, ln_ssl = -10, true N = 4,
    n_chains=1) on G graphs: Hamming error per directed edge (``THRESHOLD``),
    Err_A, delay MSE (our definition, see ``topology.metrics``), EM
    iterations, wall time (the first run includes jit compilation, reported
    separately), and the share of the true agent transitions (pairs of
    consecutive observations of one agent) present in the final sample; run
    twice: the thesis' sampler (observation exchanges only, the default) and
    with 4 tail-swap steps per sweep (``n_swap=4``, our addition).

(c) The whole Level-Two grid on one more graph (same size, 8000 observations):
    N in 2..7 x ln SSL in -7..-2, K = 20, n_swap = 4, n_chains=1, Q_simp with the library's
    default reading; wall time in all (compilation included: the first cell of
    each N compiles), the selected cell and its Hamming error.

Writes ``DIR/bench_topology.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np


def _world(seed: int, n_nodes: int, n_agents: int, n_obs: int):
    from sensorcal_jax.sim.planar_graphs import random_planar_graph
    from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic

    rng = np.random.default_rng(seed)
    pos, und = random_planar_graph(n_nodes, edge_ratio=2.0, rng=rng)
    pos = pos * 100.0
    g = graph_from_undirected(pos, und, speed=1.0)
    tr = simulate_traffic(g, n_agents, n_obs, rng=rng)
    return g, tr, pos


def _true_links(agent: np.ndarray) -> set:
    links = set()
    for a in np.unique(agent[agent >= 0]):
        idx = np.flatnonzero(agent == a)
        links.update(zip(idx[:-1].tolist(), idx[1:].tolist()))
    return links


def link_recall(truth: np.ndarray, owner: np.ndarray) -> float:
    """Share of the true consecutive-observation links of each agent that the ownership vector also has."""
    t = _true_links(truth)
    return len(t & _true_links(owner)) / max(1, len(t))


def bench_proposals(cfg: dict, seed: int) -> dict:
    import jax
    import jax.numpy as jnp

    from sensorcal_jax.models import ownership as ow
    from sensorcal_jax.topology import sampler as sp
    from sensorcal_jax.topology.mstep import mstep, transition_stats
    from sensorcal_jax.topology.reference import NumpyOwnershipSampler

    g, tr, _ = _world(seed, 12, 4, 8000)
    n, m, N = len(tr.times), g.n_nodes, 4
    data = ow.make_data(tr.times, tr.sensor, m)
    th0 = ow.initial_params(m, 35.0, 35.0, -10.0)
    st = transition_stats(data, th0, jnp.asarray(tr.agent[:, None], jnp.int32), n_agents=N)
    # two M-steps from the truth: the second classifies the true transitions under a fitted theta
    th = mstep(st, th0, 0.35, 0.0, 1.0)
    th = mstep(transition_stats(data, th, jnp.asarray(tr.agent[:, None], jnp.int32), n_agents=N), th, 0.35, 0.0, 1.0)
    th_np = ow.OwnershipParams(*(np.asarray(x, np.float64) for x in th))
    data_np = ow.make_data(tr.times, tr.sensor, m, xp=np)
    rng = np.random.default_rng(seed + 1)
    start = rng.integers(0, N, n)
    stride = sp.default_stride(N)
    tab = ow.edge_tables(th)

    out = {"n_observations": n, "n_agents": N, "n_sensors": m, "stride": stride, "n_single": 1}
    runners = {}
    for C in cfg["chains"]:

        def run(key, own, C=C):
            def body(o, k):
                rnd = sp.sweep_randomness(k, n, C, stride=stride, n_single=1)
                o, info = sp.sweep(data, tab, o, rnd, n_agents=N, stride=stride)
                return o, info.proposed[sp.EXCHANGE].sum()

            o, p = jax.lax.scan(body, own, jax.random.split(key, cfg["jax_sweeps"]))
            return o, p.sum()

        own0 = jnp.asarray(np.repeat(start[:, None], C, 1), jnp.int32)
        t0 = time.perf_counter()
        f = jax.jit(run).lower(jax.random.key(0), own0).compile()
        out[f"compile_s_C{C}"] = time.perf_counter() - t0
        runners[C] = [f, own0, 0, 0.0]
    smp = NumpyOwnershipSampler(data_np, th_np, start, N)
    np_prop, np_time = 0, 0.0
    for seg in range(cfg["segments"]):
        for r in runners.values():
            f, own, _, _ = r
            t0 = time.perf_counter()
            own, p = f(jax.random.key(100 + seg), own)
            jax.block_until_ready(own)
            r[3] += time.perf_counter() - t0
            r[1], r[2] = own, r[2] + int(p)
        p0 = smp.proposed
        t0 = time.perf_counter()
        for _ in range(cfg["numpy_sweeps"]):
            smp.sweep(rng)
        np_time += time.perf_counter() - t0
        np_prop += smp.proposed - p0
    out["numpy"] = {
        "proposals": np_prop,
        "seconds": np_time,
        "per_second": np_prop / np_time,
        "acceptance": smp.accepted / smp.proposed,
    }
    for C, (_f, own, p, t) in runners.items():
        ll_j = np.asarray(ow.loglik(data, th, own, N))
        ll_n = ow.numpy_loglik(data_np, th_np, np.asarray(own)[:, 0], N)
        out[f"jax_C{C}"] = {
            "proposals": p,
            "seconds": t,
            "per_second": p / t,
            "speedup_vs_numpy": (p / t) / out["numpy"]["per_second"],
            "final_loglik_jax_chain0": float(ll_j[0]),
            "final_loglik_numpy_oracle_chain0": ll_n,
        }
    out["true_ownership_loglik"] = ow.numpy_loglik(data_np, th_np, tr.agent, N)
    out["numpy_final_loglik"] = smp.logp
    return out


def bench_level_one(cfg: dict, seed: int, n_swap: int = 0) -> list:
    from sensorcal_jax.topology import infer_topology

    rows = []
    for gi in range(cfg["graphs"]):
        g, tr, pos = _world(seed + 1000 + gi, 12, 4, cfg["n_obs"])
        t0 = time.perf_counter()
        res = infer_topology(
            tr, 4, -10.0, seed=gi, positions=pos, K=20, max_iter=cfg["max_iter"], n_swap=n_swap, n_chains=1
        )
        wall = time.perf_counter() - t0
        met = res.metrics(g)
        rows.append(
            {
                "graph": gi,
                **met,
                "iterations": res.n_iterations,
                "converged": res.converged,
                "wall_s": wall,
                "first_iteration_s": res.history[0]["seconds"],
                "link_recall_final_sample": link_recall(tr.agent, res.samples[-1][:, 0]),
                "r_data": res.r_data,
                "final_change": res.history[-1]["change"],
                "acceptance_last": res.history[-1]["acceptance_rate"],
                "skipped_fraction_last": res.history[-1]["skipped_fraction"],
                "total_sweeps": res.summary()["total_sweeps"],
            }
        )
        print(
            f"  graph {gi:2d}: hamming/edge {met['hamming_per_edge']:.4f} ({met['hamming_edges']} edges)  "
            f"Err_A {met['err_a']:.3f}  delay MSE {met['delay_mse']:.2f}  iters {res.n_iterations:2d}  "
            f"{wall:6.1f} s  links {rows[-1]['link_recall_final_sample']:.3f}",
            flush=True,
        )
    return rows


def bench_level_two(cfg: dict, seed: int, batch: bool = False) -> dict:
    """(c) The whole Level-Two grid (N in 2..7 x ln SSL in -7..-2, 36 Level-One runs) on one graph."""
    from sensorcal_jax.topology import level_two

    g, tr, pos = _world(seed + 2000, 12, 4, cfg["n_obs"])
    t0 = time.perf_counter()
    l2 = level_two(
        tr,
        list(range(2, 8)),
        [-7.0, -6.0, -5.0, -4.0, -3.0, -2.0],
        seed=seed,
        batch=batch,
        K=20,
        max_iter=cfg["max_iter"],
        n_swap=4,
        n_chains=1,
    )
    wall = time.perf_counter() - t0
    best = l2.best
    met = best.metrics(g)
    cells = [c for row in l2.summaries for c in row]
    first = [c["wall_time_s"] for c in cells[:: len(l2.ln_ssl_grid)]]  # the first cell of each N compiles
    return {
        "batch": batch,
        "wall_s": wall,
        "cells": len(cells),
        "cell_wall_s_median": float(np.median([c["wall_time_s"] for c in cells])),
        "first_cell_of_each_n_wall_s": first,
        "total_iterations": int(sum(c["n_iterations"] for c in cells)),
        "best_n_agents": l2.best_n_agents,
        "best_ln_ssl": l2.best_ln_ssl,
        "best_hamming_per_edge": met["hamming_per_edge"],
        "best_err_a": met["err_a"],
    }


CONFIGS = {
    "full": dict(chains=(1, 8), jax_sweeps=10, numpy_sweeps=1, segments=4, graphs=10, n_obs=8000, max_iter=50),
    "quick": dict(chains=(1,), jax_sweeps=3, numpy_sweeps=1, segments=1, graphs=1, n_obs=8000, max_iter=10),
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/bench_topology")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--graphs", type=int, default=None)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--skip-level-one", action="store_true")
    ap.add_argument("--skip-proposals", action="store_true")
    ap.add_argument("--skip-level-two", action="store_true")
    a = ap.parse_args(argv)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    cfg = dict(CONFIGS["quick" if a.quick else "full"])
    if a.graphs is not None:
        cfg["graphs"] = a.graphs
    import jax

    os.makedirs(a.out, exist_ok=True)
    result = {
        "config": {k: list(v) if isinstance(v, tuple) else v for k, v in cfg.items()},
        "seed": a.seed,
        "machine": {
            "platform": platform.platform(),
            "python": sys.version.split()[0],
            "jax": jax.__version__,
            "cpu_count": os.cpu_count(),
            "devices": [str(d) for d in jax.devices()],
        },
    }
    if not a.skip_proposals:
        print("(a) observation-exchange proposals per second, same data, same target, one run")
        pb = bench_proposals(cfg, a.seed)
        result["proposals"] = pb
        print(f"  {'sampler':<22}{'proposals':>12}{'seconds':>10}{'per second':>14}{'vs NumPy':>10}")
        print(
            f"  {'numpy reference':<22}{pb['numpy']['proposals']:>12d}{pb['numpy']['seconds']:>10.2f}"
            f"{pb['numpy']['per_second']:>14.0f}{1.0:>10.1f}"
        )
        for C in cfg["chains"]:
            r = pb[f"jax_C{C}"]
            print(
                f"  {'jax blocked, C=' + str(C):<22}{r['proposals']:>12d}{r['seconds']:>10.2f}"
                f"{r['per_second']:>14.0f}{r['speedup_vs_numpy']:>10.1f}"
            )
    for variant, n_swap in (("level_one", 0), ("level_one_swap4", 4)):
        if a.skip_level_one:
            break
        print(
            f"(b) Level One, 12 nodes / 48 directed edges / 4 agents / {cfg['n_obs']} observations, K = 20, "
            f"ln SSL = -10, "
            + (
                "thesis sampler (observation exchanges only)"
                if not n_swap
                else f"+ {n_swap} tail-swap steps per sweep (not in the thesis)"
            )
        )
        rows = bench_level_one(cfg, a.seed, n_swap)
        ham = np.array([r["hamming_per_edge"] for r in rows])
        walls = np.array([r["wall_s"] for r in rows])
        result[variant] = {
            "n_swap": n_swap,
            "runs": rows,
            "share_zero_hamming": float(np.mean(ham == 0)),
            "mean_hamming_per_edge": float(ham.mean()),
            "mean_err_a": float(np.mean([r["err_a"] for r in rows])),
            "mean_delay_mse": float(np.nanmean([r["delay_mse"] for r in rows])),
            "wall_s_median": float(np.median(walls)),
            "wall_s_first_run_incl_compile": float(walls[0]),
        }
        lo = result[variant]
        print(
            f"  zero Hamming error: {lo['share_zero_hamming'] * 100:.0f}% of {len(rows)} graphs; mean Hamming/edge "
            f"{lo['mean_hamming_per_edge']:.4f}; mean Err_A {lo['mean_err_a']:.3f}; median wall "
            f"{lo['wall_s_median']:.1f} s (first run incl. compile {lo['wall_s_first_run_incl_compile']:.1f} s)"
        )
    if not a.skip_level_two:
        print(
            f"(c) the whole Level-Two grid, N in 2..7 x ln SSL in -7..-2 (36 Level-One runs), 12 nodes / 4 agents / "
            f"{cfg['n_obs']} observations, K = 20, n_swap = 4, cells in a Python loop"
        )
        r = bench_level_two(cfg, a.seed)
        result["level_two"] = r
        print(
            f"  {r['wall_s']:.0f} s for {r['cells']} cells ({r['total_iterations']} EM iterations; median cell "
            f"{r['cell_wall_s_median']:.1f} s; first cell of each N, with compilation: "
            + ", ".join(f"{x:.0f}" for x in r["first_cell_of_each_n_wall_s"])
            + " s); selected N = "
            f"{r['best_n_agents']}, ln SSL = {r['best_ln_ssl']:g}, Hamming/edge {r['best_hamming_per_edge']:.4f}"
        )
    path = os.path.join(a.out, "bench_topology.json")
    with open(path, "w") as f:
        json.dump(result, f, indent=1, default=float)
    print(f"wrote {path}")
    return result


if __name__ == "__main__":
    main()
