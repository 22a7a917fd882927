"""Topology from the order of detections alone (thesis Ch.4) from a YAML config.

    python -m experiments.ordering configs/ordering/default.yaml [--out DIR] [--trials N] [--seed S]
                                   [--no-plots] [--quiet]

Data: the Ch.3 traffic simulator with the time stamps dropped (``data: {n_nodes,
n_edges, n_agents, n_observations, speed, area}``: a random planar graph with
``n_edges`` undirected connections, both directions walked, so 2 * n_edges
directed edges), or a file (``data: {file: PATH}``): the Ch.3 ``time,sensor``
events CSV (times only order the rows) or a CSV with a ``sensor`` column alone,
in arrival order (``sensorcal_jax.io.ordering``).  A file is one network:
trials must be 1, there is no truth and no sweep.

Inference (``sensorcal_jax.topology.order_topology``): every method of
``inference.methods`` (greedy, threshold, exact, nico, greedy_prune); the first
is the main one.  ``inference.n_agents``: an integer, ``null`` (search N,
Theorem 3: ``n_max``, ``tol``, ``rule`` stop (the thesis') or knee (ours), see
``topology.ordering.infer``) or ``true`` (the simulator's number of agents).

Sweeps (the figures): ``sweep`` maps up to two of ``data.n_edges``,
``data.n_agents``, ``data.n_observations`` and ``inference.n_agents`` to value
lists; every combination is a cell, run on ``trials`` graphs.  A trial's graph
and traffic depend on the seed, the trial and the swept data keys other than
``data.n_observations`` (the observation counts are prefixes of one simulated
sequence: the first n detections), so cells differ only in what is swept.
``needed`` (with ``data.n_observations`` swept): per trial, the smallest swept
count whose Hamming distance is <= ``needed.hamming_max`` (censored at the
largest when none is).

Writes to DIR (default ``runs/<config name>``): ``config.resolved.yaml``;
``topology.json`` (the main method on trial 0 of the first cell: ``sensors``,
``edges`` as [from, to] labels, per-edge ``tally``, ``n_agents`` used,
``n_curve``, with truth ``hamming``; the other methods under ``methods``);
``summary.json`` (per cell and method: mean / sd Hamming over the trials,
missed / extra edges, seconds; the ``needed`` counts; ``checks`` against
``targets``); figures ``topology.png`` (inferred graph and N curve) and, with a
sweep, ``sweep.png``, unless --no-plots.

Hamming distance: the number of ordered sensor pairs on which the inferred and
the true directed graphs differ (Ch.3 §4.1 without the division by m; the
figures' and targets' metric).  Beside it ``mean_hamming_undirected``: the
unordered pairs on which the graphs differ once each is made undirected (an
edge either way), the other reading of "the Hamming distance between the true
and inferred graph" for graphs whose every connection is walked both ways.
"""

from __future__ import annotations

import itertools
import os
import sys
import time

import numpy as np

from experiments import _ordering_config
from experiments._ordering_config import resolve_config
from experiments._ordering_plot import plot_sweep
from experiments._ordering_warm import report_warm, run_warm
from sensorcal_jax.runs.cli import Driver
from sensorcal_jax.runs.config import ConfigError, print_checks
from sensorcal_jax.runs.folder import write_run_folder

settings = _ordering_config.settings  # the declaration, where docs/configs.md reads it


# -- data ---------------------------------------------------------------------------------------------------------
def _cells(cfg) -> list[dict]:
    sw = cfg["sweep"]
    keys = list(sw)
    return [dict(zip(keys, vals)) for vals in itertools.product(*(sw[k] for k in keys))] or [{}]


def _value(cfg, cell, key):
    if key in cell:
        return cell[key]
    sec, k = key.split(".")
    return cfg[sec][k]


def _world(cfg, cell, trial):
    """(true TrafficGraph, positions, full sensor sequence) of one trial for the data keys of ``cell``."""
    from sensorcal_jax.sim.planar_graphs import random_planar_graph
    from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic

    d = cfg["data"]
    n_edges, n_agents = int(_value(cfg, cell, "data.n_edges")), int(_value(cfg, cell, "data.n_agents"))
    n_obs = max(cfg["sweep"].get("data.n_observations", [d["n_observations"]]))
    rng = np.random.default_rng([cfg["seed"], trial, n_edges, n_agents])
    try:
        pos, und = random_planar_graph(int(d["n_nodes"]), n_edges=n_edges, rng=rng, area=float(d["area"]))
        g = graph_from_undirected(pos, und, speed=float(d["speed"]))
        tr = simulate_traffic(g, n_agents, int(n_obs), rng=rng)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"config: data: {e}") from None
    return g, pos, np.asarray(tr.sensor, np.int64)


def _infer(cfg, data, n_agents, method, positions=None, labels=None):
    from sensorcal_jax.topology.ordering.infer import order_topology

    inf = cfg["inference"]
    return order_topology(
        data,
        n_agents,
        method=method,
        self_loops=inf["self_loops"],
        n_max=inf["n_max"],
        tol=inf["tol"],
        full_curve=inf["full_curve"],
        rule=inf["rule"],
        mu_reading=inf["mu_reading"],
        cover_time_limit=inf["cover_time_limit"],
        positions=positions,
        labels=labels,
    )


def _n_agents(cfg, cell):
    n = _value(cfg, cell, "inference.n_agents")
    return int(_value(cfg, cell, "data.n_agents")) if n is True else n


# -- runs ---------------------------------------------------------------------------------------------------------
def _run_file(cfg, out_dir):
    from sensorcal_jax.io.ordering import load_order

    path = cfg["data"]["file"]
    data = load_order(path, allow_case_variants=cfg["data"]["allow_case_variants"])
    first, results = None, {}
    for m in cfg["inference"]["methods"]:
        try:
            r = _infer(cfg, data, cfg["inference"]["n_agents"], m)
        except ValueError as e:
            raise ValueError(f"data file {path!r}: {e}") from None
        results[m] = r
        first = first or r
    rec = first.record()
    rec["data_file"] = path
    rec["file_has_times"] = bool(data.has_times)
    rec["methods"] = {m: r.record() for m, r in results.items() if r is not first}
    return rec, first, None, None, {"file": path, "methods": {m: r.summary() for m, r in results.items()}}


def _stats(rows):
    h = np.array([r["hamming"] for r in rows], float)
    return {
        "mean_hamming": float(h.mean()),
        "sd_hamming": float(h.std(ddof=1)) if h.size > 1 else 0.0,
        "max_hamming": float(h.max()),
        "perfect_fraction": float(np.mean(h == 0)),
        "mean_hamming_undirected": float(np.mean([r["hamming_undirected"] for r in rows])),
        "mean_missed": float(np.mean([r["missed"] for r in rows])),
        "mean_extra": float(np.mean([r["extra"] for r in rows])),
        "mean_n_agents": float(np.mean([r["n_agents"] for r in rows])),
        "n_agents_correct_fraction": float(np.mean([r["n_agents"] == r["true_n_agents"] for r in rows])),
        "mean_seconds": float(np.mean([r["seconds"] for r in rows])),
        "n_trials": int(h.size),
        "hamming": h.tolist(),
        **(
            {"cover_optimal_fraction": float(np.mean([r["cover_optimal"] for r in rows]))}
            if "cover_optimal" in rows[0]
            else {}
        ),
    }


def _run_sim(cfg, out_dir, progress):
    from sensorcal_jax.topology.ordering.result import true_adjacency

    cells = _cells(cfg)
    methods = cfg["inference"]["methods"]
    rows = {(i, m): [] for i in range(len(cells)) for m in methods}
    first = None
    worlds = {}
    bar = None
    if progress and len(cells) * cfg["trials"] > 1:
        from tqdm import tqdm

        bar = tqdm(total=len(cells) * cfg["trials"], desc="ordering cells x trials", mininterval=1.0)
    for t in range(cfg["trials"]):
        worlds.clear()
        for i, cell in enumerate(cells):
            wkey = (int(_value(cfg, cell, "data.n_edges")), int(_value(cfg, cell, "data.n_agents")))
            if wkey not in worlds:
                worlds[wkey] = _world(cfg, cell, t)
            g, pos, seq = worlds[wkey]
            n_obs = int(_value(cfg, cell, "data.n_observations"))
            ta = true_adjacency(g, g.n_nodes)
            for m in methods:
                t0 = time.perf_counter()
                r = _infer(
                    cfg, seq[:n_obs], _n_agents(cfg, cell), m, positions=pos, labels=[str(k) for k in range(g.n_nodes)]
                )
                sec = time.perf_counter() - t0
                und = np.triu((r.adjacency | r.adjacency.T) != (ta | ta.T), 1)
                rows[(i, m)].append(
                    {
                        "hamming": r.hamming(g),
                        "hamming_undirected": int(und.sum()),
                        "missed": int(np.sum(ta & ~r.adjacency)),
                        "extra": int(np.sum(~ta & r.adjacency)),
                        "n_agents": r.n_agents,
                        "seconds": sec,
                        "n_edges": r.n_edges,
                        "n_true_edges": int(ta.sum()),
                        "true_n_agents": int(_value(cfg, cell, "data.n_agents")),
                        **({"cover_optimal": bool(r.cover["optimal"])} if r.cover is not None else {}),
                    }
                )
                if t == 0 and i == 0 and first is None:
                    first = (r, g, pos, {})
                if t == 0 and i == 0 and r is not first[0]:
                    first[3][m] = r.record(g)
            if bar:
                bar.update()
    if bar:
        bar.close()
    out_cells = []
    for i, cell in enumerate(cells):
        entry = {"cell": cell, "methods": {m: _stats(rows[(i, m)]) for m in methods}}
        out_cells.append(entry)
    needed = _needed(cfg, cells, rows, methods)
    r, g, pos, others = first
    rec = r.record(g)
    rec["methods"] = others
    rec["true_n_agents"] = int(_value(cfg, cells[0], "data.n_agents"))
    return rec, r, g, pos, {"cells": out_cells, "needed": needed}


def _needed(cfg, cells, rows, methods):
    """Per (cell without n_observations, method): the smallest swept count reaching hamming_max, per trial."""
    hmax = cfg["needed"]["hamming_max"]
    if hmax is None:
        return None
    grid = cfg["sweep"]["data.n_observations"]
    groups = {}
    for i, cell in enumerate(cells):
        key = tuple((k, v) for k, v in cell.items() if k != "data.n_observations")
        groups.setdefault(key, []).append((cell["data.n_observations"], i))
    out = []
    for key, members in groups.items():
        members.sort()
        ent = {"cell": dict(key), "hamming_max": hmax, "methods": {}}
        for m in methods:
            per_trial, censored = [], 0
            for t in range(cfg["trials"]):
                hit = [n for n, i in members if rows[(i, m)][t]["hamming"] <= hmax]
                if hit:
                    per_trial.append(hit[0])
                else:
                    per_trial.append(max(grid))
                    censored += 1
            a = np.array(per_trial, float)
            ent["methods"][m] = {
                "needed_mean": float(a.mean()),
                "needed_sd": float(a.std(ddof=1)) if a.size > 1 else 0.0,
                "censored": censored,
                "needed": per_trial,
            }
        out.append(ent)
    return out


def _lookup(summary, method, metric, cell):
    pools = summary.get("needed") if metric == "needed_mean" else summary.get("cells")
    for e in pools or []:
        if {k: v for k, v in e["cell"].items()} == cell:
            return e["methods"][method][metric]
    raise ConfigError(f"config: targets: no cell {cell} with {metric} in the sweep")


def _cell_name(cell: dict) -> str:
    return "_".join(f"{k.split('.')[1]}{v}" for k, v in cell.items())


def _target_data(targets, summary) -> tuple[list[dict], dict]:
    """The config's targets (a method's metric in a sweep cell below a bound, or below the same in another cell)
    as target data (:mod:`sensorcal_jax.runs.targets`) and the numbers they read."""
    specs, values = [], {}
    for t in targets:
        if "max" in t:
            name = f"{t['method']}_{t['metric']}_" + _cell_name(t["cell"])
            values[name] = _lookup(summary, t["method"], t["metric"], t["cell"])
            specs.append({"name": name, "metric": name, "lt": t["max"]})
        else:
            name = f"{t['method']}_{t['metric']}_" + _cell_name(t["less"]) + "_lt_" + _cell_name(t["than"])
            a = _lookup(summary, t["method"], t["metric"], t["less"])
            b = _lookup(summary, t["method"], t["metric"], t["than"])
            values.update({f"{name}.less": a, f"{name}.than": b, f"{name}.pair": [a, b]})
            text = f"{t['less']} < {t['than']}".replace("{", "{{").replace("}", "}}")
            specs.append(
                {
                    "name": name,
                    "metric": f"{name}.less",
                    "lt": {"metric": f"{name}.than"},
                    "value": f"{name}.pair",
                    "target": text,
                }
            )
    return specs, values


def _checks(cfg, summary):
    from sensorcal_jax.runs.targets import check_targets

    return check_targets(*_target_data(cfg["targets"], summary))


def run(cfg: dict, out_dir: str, progress: bool = True) -> dict:
    if cfg["data"]["file"] is not None:
        from sensorcal_jax.io.ordering import load_order

        # data errors before anything is written
        load_order(cfg["data"]["file"], allow_case_variants=cfg["data"]["allow_case_variants"])
    os.makedirs(out_dir, exist_ok=True)
    write_run_folder(out_dir, config=cfg)
    t0 = time.perf_counter()
    if cfg["bench"]["n_observations"] is not None:
        from experiments._ordering_bench import bench_ordering

        b = {k: v for k, v in cfg["bench"].items() if k != "greedy_max_s"}
        summary = {"config_name": cfg["name"], "bench": bench_ordering(**b, seed=cfg["seed"])}
        lim = cfg["bench"]["greedy_max_s"]
        if lim is not None and "greedy" in summary["bench"]["methods"]:
            v = summary["bench"]["methods"]["greedy"]["best_s"]
            summary["checks"] = {"greedy_wall_time": {"value": v, "target": f"< {lim} s", "pass": bool(v < lim)}}
        summary["wall_time_s"] = time.perf_counter() - t0
        write_run_folder(out_dir, summary=summary)
        return summary
    if cfg["warm_start"]["level_one_config"] or cfg["warm_start"]["level_two_config"]:
        summary = {"config_name": cfg["name"], "warm_start": run_warm(cfg, progress)}
        summary["wall_time_s"] = time.perf_counter() - t0
        write_run_folder(out_dir, summary=summary)
        return summary
    if cfg["data"]["file"] is not None:
        rec, res, g, pos, body = _run_file(cfg, out_dir)
    else:
        rec, res, g, pos, body = _run_sim(cfg, out_dir, progress)
    res.save(out_dir, rec)
    summary = {"config_name": cfg["name"], "trials": cfg["trials"], "wall_time_s": time.perf_counter() - t0, **body}
    checks = _checks(cfg, summary)
    if checks:
        summary["checks"] = checks
    write_run_folder(out_dir, summary=summary)
    if cfg["output"]["plots"]:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        plt.close(res.plot(path=os.path.join(out_dir, "topology.png"), true_graph=g))
        if cfg["sweep"]:
            plot_sweep(cfg, summary, os.path.join(out_dir, "sweep.png"))
    return summary


def _report(summary, out):
    print(f"wrote {out}: {summary['wall_time_s']:.1f} s")
    if "bench" in summary:
        b = summary["bench"]
        print(
            f"  {b['n_observations']} observations, {b['n_nodes']} nodes, N = {b['n_agents']} "
            f"(simulation {b['simulate_s']:.1f} s, not counted)"
        )
        for m, x in b["methods"].items():
            print(f"  {m}: {x['best_s']:.2f} s (best of {len(x['times_s'])}), Hamming {x['hamming']}")
    report_warm(summary.get("warm_start", {}))
    if "file" in summary:
        for m, s in summary["methods"].items():
            print(
                f"  {m}: N = {s['n_agents']}{' (searched)' if s['searched'] else ''}, {s['n_edges']} edges, "
                f"N curve {s['n_curve']}"
            )
    for e in summary.get("cells", []):
        cell = ", ".join(f"{k.split('.')[1]}={v}" for k, v in e["cell"].items()) or "(one cell)"
        parts = [f"{m} {s['mean_hamming']:.2f} +- {s['sd_hamming']:.2f}" for m, s in e["methods"].items()]
        print(f"  {cell}: mean Hamming " + "; ".join(parts))
    for e in summary.get("needed") or []:
        cell = ", ".join(f"{k.split('.')[1]}={v}" for k, v in e["cell"].items())
        parts = [f"{m} {s['needed_mean']:.0f} ({s['censored']} censored)" for m, s in e["methods"].items()]
        print(f"  {cell}: observations to Hamming <= {e['hamming_max']}: " + "; ".join(parts))
    print_checks(summary.get("checks"))


# the driver, declared once: its command line (main) and a Python entry (DRIVER(config, out) -> summary)
DRIVER = Driver("experiments.ordering", __doc__, "configs/ordering/", resolve_config, run, _report, jax=False)


def main(argv=None) -> int:
    return DRIVER.main(argv)


if __name__ == "__main__":
    sys.exit(main())
