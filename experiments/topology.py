"""Topology inference from non-discriminating detections (thesis Ch.3) from a YAML config.

    python -m experiments.topology configs/topology/default.yaml [--out DIR] [--trials N] [--seed S]
                                   [--no-plots] [--quiet]

Data: the Ch.3 §4.1 traffic simulator on random planar graphs (``data: {n_nodes,
edge_ratio, n_agents, n_observations, white_noise, systematic_noise, speed}``;
positions uniform in [0, area]^2, mean transit time = edge length / speed), or
an events CSV (``data: {file: PATH, min_events, dead_time}``, header ``time,sensor``;
one network, so trials must be 1 and there is no truth).  A file's exact duplicate
(time, sensor) rows are dropped and its sensors with fewer than ``min_events``
(default 5) detections left out, near-duplicates (one sensor, less than
``dead_time`` seconds apart; default 0 = not checked) counted, each with a warning
(``sensorcal_jax.io.events.clean_events``; printed once, one line, by ``sensorcal_jax.runs.warn``); the
counts are the summary's ``data_hygiene``.

Inference: Level One (``infer_topology``) when ``inference.n_agents`` and
``inference.ln_ssl`` are both given; a null one is searched by Level Two
(``level_two``) over ``n_agents_grid`` / ``ln_ssl_grid`` (the given one is a
one-value grid).  The ``inference`` keys named like ``MCEMSettings`` fields
(``K``, ``n_chains``, ``max_iter``, ...) are its Level-One settings, null
meaning the library default.

Writes to DIR (default ``runs/<config name>``): ``config.resolved.yaml``;
trial 0's ``TopologyResult.save``: ``topology.json`` (``sensors`` in matrix
order, ``transition_matrix`` with the source/sink last, ``delay_mean``,
``delay_sd``, ``edges`` thresholded at ``THRESHOLD`` as [from, to] label pairs
without the source/sink, ``edge_support`` (per edge: ``probability`` a_ij,
``transitions`` = mean direct transitions per sample of the last E-step,
``posterior_probability`` = share of those samples whose own transition matrix
has the edge; ``edge_transitions`` / ``edge_posterior_probability`` as full
matrices), ``n_agents``, ``ln_ssl``, ``data_ratio``, with Level
Two ``q_simp``, with truth ``hamming_per_edge`` and ``err_a``) and
``result.npz`` (``TopologyResult.load(DIR)``); ``summary.json`` (per-trial records, the
aggregate and ``checks`` against ``targets``); figures ``topology.png`` and,
``delays.png`` (delay histograms of the strongest edges with their fitted densities) and, with Level Two,
``level2.png`` (trial 0), unless --no-plots.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from experiments import _topology_config
from experiments._topology_config import _BASELINES, _LEVEL_TWO_KEYS, legacy_targets, mcem_settings, resolve_config
from sensorcal_jax.runs.cli import Driver
from sensorcal_jax.runs.config import ConfigError, print_aggregate, print_checks
from sensorcal_jax.runs.folder import write_run_folder
from sensorcal_jax.runs.warn import add_warning
from sensorcal_jax.topology import THRESHOLD

settings = _topology_config.settings  # the declaration, where docs/configs.md reads it


# -- data ---------------------------------------------------------------------------------------------------------
def _load_file(path, min_events, dead_time, n_agents, allow_case_variants=False):
    """The events file without exact duplicates, then without its stray sensors (``clean_events``); a file
    with fewer events than ``n_agents`` is refused first (no filtering can mend that)."""
    from sensorcal_jax.io.events import clean_events, load_events

    # exact duplicates dropped, near ones counted
    ev = load_events(path, min_sensors=1, dead_time=dead_time, allow_case_variants=allow_case_variants)
    where = f"events file {os.fspath(path)!r}"
    if n_agents is not None and len(ev) < n_agents:
        raise ValueError(
            f"{where}: {len(ev)} events but inference.n_agents = {n_agents}; need at least one event per agent"
        )
    out = clean_events(ev, min_events, 0.0, where)
    hyg = dict(ev.hygiene)
    hyg.update({k: out.hygiene[k] for k in ("min_events", "sensors_dropped", "stray_events_dropped", "n_events")})
    if out.n_sensors < 2:
        left = hyg["sensors_dropped"]
        why = (
            f" after leaving out {sorted(left)} (fewer than data.min_events = {min_events} detections)" if left else ""
        )
        raise ValueError(
            f"{where}: only {out.n_sensors} distinct sensor(s) ({list(out.labels)}){why}; topology "
            "inference needs at least 2"
        )
    return type(out)(out.times, out.sensor, out.labels, hyg)


def _world(cfg, trial):
    """(events, true TrafficGraph or None, positions or None) of one trial."""
    from sensorcal_jax.topology import as_events

    d = cfg["data"]
    if d["file"] is not None:  # its EventsWarnings (rows dropped or flagged) reach the user through runs.warn
        ev = _load_file(
            d["file"], d["min_events"], float(d["dead_time"]), cfg["inference"]["n_agents"], d["allow_case_variants"]
        )
        return ev, None, None
    from sensorcal_jax.sim.planar_graphs import random_planar_graph
    from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic

    rng = np.random.default_rng(cfg["seed"] * 100003 + trial)
    try:
        pos, und = random_planar_graph(
            int(d["n_nodes"]), edge_ratio=float(d["edge_ratio"]), rng=rng, area=float(d["area"])
        )
        g = graph_from_undirected(pos, und, speed=float(d["speed"]))
        tr = simulate_traffic(
            g,
            int(d["n_agents"]),
            int(d["n_observations"]),
            rng=rng,
            white_noise=float(d["white_noise"]),
            systematic_noise=float(d["systematic_noise"]),
            systematic_factor=float(d["systematic_factor"]),
        )
    except (TypeError, ValueError) as e:
        raise ConfigError(f"config: data: {e}") from None
    return as_events(tr), g, pos


# -- one trial ----------------------------------------------------------------------------------------------------


def _infer(cfg, events, positions, seed):
    """(TopologyResult, Level2Result or None)."""
    from sensorcal_jax.topology import infer_topology, level_two

    inf = cfg["inference"]
    settings = mcem_settings(inf)
    if inf["n_agents"] is not None and inf["ln_ssl"] is not None:
        res = infer_topology(events, int(inf["n_agents"]), float(inf["ln_ssl"]), settings, seed, positions=positions)
        return res, None
    ng = [inf["n_agents"]] if inf["n_agents"] is not None else inf["n_agents_grid"]
    lg = [inf["ln_ssl"]] if inf["ln_ssl"] is not None else inf["ln_ssl_grid"]
    lg = [float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v for v in lg]
    l2 = level_two(events, ng, lg, settings, seed, positions=positions, **{k: inf[k] for k in _LEVEL_TWO_KEYS})
    return l2.best, l2


def _grid_truth(l2, graph, sensors_only: bool, shaping: dict) -> dict:
    """Level Two against the truth: every cell's Err_A / Hamming, the selected cell's rank, and the cell the
    other reading of A_simp (``sensors_only`` flipped) would have selected."""
    from sensorcal_jax.topology.level2 import q_simp_terms

    cells = [(i, j) for i in range(len(l2.n_agents_grid)) for j in range(len(l2.ln_ssl_grid))]
    mets = {c: l2.results[c[0]][c[1]].metrics(graph, THRESHOLD) for c in cells}
    err = np.array([[mets[(i, j)]["err_a"] for j in range(len(l2.ln_ssl_grid))] for i in range(len(l2.n_agents_grid))])
    ham = np.array(
        [[mets[(i, j)]["hamming_per_edge"] for j in range(len(l2.ln_ssl_grid))] for i in range(len(l2.n_agents_grid))]
    )

    def rank(c):  # (1 + number of cells with a strictly smaller Err_A) / number of cells
        return float((1 + np.sum(err < err[c])) / err.size)

    alt = not sensors_only
    q_alt = np.array(
        [
            [
                q_simp_terms(l2.results[i][j], **{**shaping, "sensors_only": alt})["q_simp"]
                for j in range(len(l2.ln_ssl_grid))
            ]
            for i in range(len(l2.n_agents_grid))
        ]
    )
    ai, aj = divmod(int(np.argmax(np.where(np.isfinite(q_alt), q_alt, -np.inf))), len(l2.ln_ssl_grid))
    return {
        "err_a_grid": err.tolist(),
        "hamming_grid": ham.tolist(),
        "selected_err_a_rank": rank(l2.best_index),
        "best_err_a": float(err.min()),
        "alt_reading": {
            "sensors_only": alt,
            "q_simp": q_alt.tolist(),
            "n_agents": int(l2.n_agents_grid[ai]),
            "ln_ssl": float(l2.ln_ssl_grid[aj]),
            "err_a": float(err[ai, aj]),
            "hamming_per_edge": float(ham[ai, aj]),
            "err_a_rank": rank((ai, aj)),
        },
    }


def _ellis(cfg, events):
    from sensorcal_jax.topology import as_events
    from sensorcal_jax.topology.baselines import ellis_topology

    e = cfg["ellis"]
    kw = {}
    if e["window_factor"] is not None:
        ev = as_events(events)
        kw["window"] = float(e["window_factor"]) * ev.n_sensors * float(ev.times[-1] - ev.times[0]) / len(ev)
        if e["bins"] is not None:
            kw["bin_width"] = kw["window"] / float(e["bins"])
    if e["weight"] is not None:
        kw["weight"] = float(e["weight"])
    return ellis_topology(events, **kw)


def _extras(cfg, events, graph, positions, res, l2, seed) -> dict:
    """The reference Level-One run, the baselines, and Level Two's grid against the truth, for one trial."""
    from sensorcal_jax.topology import infer_topology
    from sensorcal_jax.topology.baselines import mpz_transition_matrix

    inf = cfg["inference"]
    out = {}
    if inf["reference_ln_ssl"] is not None:
        ref = infer_topology(
            events, int(inf["n_agents"]), float(inf["reference_ln_ssl"]), mcem_settings(inf), seed, positions=positions
        )
        r = {
            "ln_ssl": float(ref.ln_ssl),
            "data_ratio": float(ref.r_data),
            "n_iterations": int(ref.n_iterations),
            "runtime_s": float(ref.wall_time_s),
        }
        if graph is not None:
            met = ref.metrics(graph, THRESHOLD)
            r.update({k: met[k] for k in ("hamming_per_edge", "err_a", "delay_mse")})
        out["reference"] = r
    if cfg["baselines"]:
        k = int(inf["n_agents"] if inf["n_agents"] is not None else res.n_agents)
        out["baselines"] = {}
        for name in cfg["baselines"]:
            t0 = time.perf_counter()
            est = _ellis(cfg, events) if name == "ellis" else mpz_transition_matrix(events, k)
            b = {"runtime_s": time.perf_counter() - t0, "n_edges": int(est.adjacency(THRESHOLD).sum())}
            if graph is not None:
                met = est.metrics(graph, THRESHOLD)
                b.update({kk: met[kk] for kk in ("hamming_per_edge", "err_a", "delay_mse")})
            out["baselines"][name] = b
    if l2 is not None and graph is not None and l2.results is not None:
        shaping = {k: inf[k] for k in _LEVEL_TWO_KEYS if k != "batch"}
        out["level_two_truth"] = _grid_truth(l2, graph, bool(inf["sensors_only"]), shaping)
    return out


def _nanmax(values) -> float:
    v = np.asarray(values, float)
    v = v[~np.isnan(v)]
    return float(v.max()) if v.size else float("nan")


def aggregate(records: list[dict]) -> dict:
    out = {
        "n_trials": len(records),
        "runtime_s": float(sum(r["runtime_s"] for r in records)),
        "runtime_s_mean": float(np.mean([r["runtime_s"] for r in records])),
        "mean_iterations": float(np.mean([r["n_iterations"] for r in records])),
        "mean_total_sweeps": float(np.mean([r["total_sweeps"] for r in records])),
        "max_edge_rhat": _nanmax([r["max_edge_rhat"] for r in records]),
    }
    s = [r for r in records if "hamming_per_edge" in r]
    if s:
        ham = np.array([r["hamming_per_edge"] for r in s], float)
        out.update(
            {
                "n_trials_with_truth": len(s),
                "perfect_fraction": float(np.mean(ham == 0)),
                "mean_hamming_per_edge": float(ham.mean()),
                "max_hamming_per_edge": float(ham.max()),
                "mean_err_a": float(np.mean([r["err_a"] for r in s])),
            }
        )
        if all("true_n_agents" in r for r in s) and any("q_simp" in r for r in s):
            out["n_agents_correct_fraction"] = float(np.mean([r["n_agents"] == r["true_n_agents"] for r in s]))
        d = np.array([r["delay_mse"] for r in s], float)  # nan where no true edge got an estimate
        out["mean_delay_mse"] = float(np.nanmean(d)) if np.isfinite(d).any() else float("nan")
        out["delay_mse_nan_trials"] = int(np.sum(~np.isfinite(d)))
        out["mean_rejected_fraction"] = float(np.mean([1.0 - r["data_ratio"] for r in s]))
        ref = [r["reference"] for r in s if "reference" in r]
        if len(ref) == len(s):
            out["reference_ln_ssl"] = ref[0]["ln_ssl"]
            out["reference_mean_hamming_per_edge"] = float(np.mean([r["hamming_per_edge"] for r in ref]))
            out["reference_mean_err_a"] = float(np.mean([r["err_a"] for r in ref]))
            out["reference_mean_rejected_fraction"] = float(np.mean([1.0 - r["data_ratio"] for r in ref]))
            rd = np.array([r["delay_mse"] for r in ref], float)
            out["reference_mean_delay_mse"] = float(np.nanmean(rd)) if np.isfinite(rd).any() else float("nan")
            out["delay_mse_ratio"] = out["mean_delay_mse"] / out["reference_mean_delay_mse"]
        for name in _BASELINES:
            b = [r["baselines"][name] for r in s if name in r.get("baselines", {})]
            if len(b) != len(s):
                continue
            bh = np.array([x["hamming_per_edge"] for x in b], float)
            out[f"{name}_mean_hamming_per_edge"] = float(bh.mean())
            out[f"{name}_max_hamming_per_edge"] = float(bh.max())
            out[f"{name}_mean_err_a"] = float(np.mean([x["err_a"] for x in b]))
            out[f"{name}_mean_ratio"] = float(ham.mean() / bh.mean()) if bh.mean() > 0 else float("nan")
            out[f"trials_worse_than_{name}"] = int(np.sum(ham > bh))
        lt = [r["level_two_truth"] for r in s if "level_two_truth" in r]
        if len(lt) == len(s):
            rk = np.array([x["selected_err_a_rank"] for x in lt])
            out["selected_err_a_rank_mean"] = float(rk.mean())
            out["selected_err_a_rank_max"] = float(rk.max())
            out["selected_in_best_20pct_fraction"] = float(np.mean(rk <= 0.2))
            alt = [x["alt_reading"] for x in lt]
            out["alt_reading"] = {
                "sensors_only": alt[0]["sensors_only"],
                "n_agents_correct_fraction": float(
                    np.mean([a["n_agents"] == r["true_n_agents"] for a, r in zip(alt, s)])
                ),
                "mean_hamming_per_edge": float(np.mean([a["hamming_per_edge"] for a in alt])),
                "mean_err_a": float(np.mean([a["err_a"] for a in alt])),
                "selected_err_a_rank_mean": float(np.mean([a["err_a_rank"] for a in alt])),
                "selected_in_best_20pct_fraction": float(np.mean([a["err_a_rank"] <= 0.2 for a in alt])),
            }
    return out


def _checks(cfg, agg):
    """{name: {value, target, pass}} for every target given whose aggregate exists (nan fails):
    :func:`sensorcal_jax.runs.targets.check_targets` on the config's targets (a list, or the named thresholds)."""
    from sensorcal_jax.runs.targets import check_targets

    t = cfg["targets"]
    return check_targets(t if isinstance(t, list) else legacy_targets(t), agg)


def _plot(out_dir, res, l2, graph, positions):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = res.plot(path=os.path.join(out_dir, "topology.png"), positions=positions, true_graph=graph)
    plt.close(fig)
    fig = res.plot_delays(path=os.path.join(out_dir, "delays.png"))
    plt.close(fig)
    if l2 is not None:
        fig = l2.plot(path=os.path.join(out_dir, "level2.png"))
        plt.close(fig)


def run(cfg: dict, out_dir: str, progress: bool = True) -> dict:
    os.makedirs(out_dir, exist_ok=True)
    first = _world(cfg, 0)  # data errors surface before anything is written
    write_run_folder(out_dir, config=cfg)
    bar = None
    if progress and cfg["trials"] > 1:
        from tqdm import tqdm

        bar = tqdm(total=cfg["trials"], desc="topology trials", mininterval=1.0)
    t0 = time.perf_counter()
    records = []
    for t in range(cfg["trials"]):
        events, graph, pos = first if t == 0 else _world(cfg, t)
        res, l2 = _infer(cfg, events, pos, cfg["seed"] + t)
        rec = res.record(graph, l2)
        rec.update(_extras(cfg, events, graph, pos, res, l2, cfg["seed"] + t))
        if graph is not None:
            rec["true_n_agents"] = int(cfg["data"]["n_agents"])
        if t == 0:
            res.save(out_dir, rec)
            if cfg["output"]["plots"]:
                _plot(out_dir, res, l2, graph, pos)
        records.append(rec)
        if bar:
            bar.update()
    if bar:
        bar.close()
    keep = (
        "hamming_per_edge",
        "hamming_edges",
        "n_true_edges",
        "err_a",
        "delay_mse",
        "n_agents",
        "true_n_agents",
        "ln_ssl",
        "q_simp",
        "data_ratio",
        "n_iterations",
        "total_sweeps",
        "converged",
        "max_edge_rhat",
        "runtime_s",
        "edges",
        "reference",
        "baselines",
        "level_two_truth",
    )
    agg = aggregate(records)
    summary = {
        "config_name": cfg["name"],
        "trials": len(records),
        "wall_time_s": time.perf_counter() - t0,
        "aggregate": agg,
        "per_trial": [{"trial": i, **{k: r[k] for k in keep if k in r}} for i, r in enumerate(records)],
    }
    if first[0].hygiene is not None:
        summary["data_hygiene"] = first[0].hygiene
    checks = _checks(cfg, agg)
    if checks:
        summary["checks"] = checks
    stopped = [i for i, r in enumerate(records) if r.get("converged") is False]
    if stopped:
        add_warning(
            summary,
            "not_converged",
            f"trial(s) {stopped} of {len(records)}: Monte Carlo EM stopped at inference.max_iter before its "
            "estimate settled; the topology may change with more iterations (a larger inference.max_iter)",
        )
    write_run_folder(out_dir, summary=summary)
    return summary


def _report(summary, out):
    agg = summary["aggregate"]
    print(f"wrote {out}: {summary['trials']} trial(s), {summary['wall_time_s']:.1f} s")
    h = summary.get("data_hygiene")
    if h is not None:
        print(
            f"  data: {h['n_events']} events kept of {h['n_rows']} rows; {h['exact_duplicates_dropped']} exact "
            f"duplicate(s) dropped, {len(h['sensors_dropped'])} sensor(s) with fewer than {h['min_events']} "
            f"detections left out {sorted(h['sensors_dropped'])}, {h['near_duplicates']} near-duplicate(s) "
            f"within dead_time = {h['dead_time']:g} s"
        )
    t0 = summary["per_trial"][0]
    print(
        f"  trial 0: N = {t0['n_agents']}, ln SSL = {t0['ln_ssl']:g}, {len(t0['edges'])} edges, "
        f"data ratio {t0['data_ratio']:.3f}"
    )
    print_aggregate(
        agg,
        (
            "perfect_fraction",
            "mean_hamming_per_edge",
            "max_hamming_per_edge",
            "mean_err_a",
            "mean_delay_mse",
            "mean_rejected_fraction",
            "reference_mean_hamming_per_edge",
            "reference_mean_delay_mse",
            "delay_mse_ratio",
            "ellis_mean_hamming_per_edge",
            "ellis_mean_ratio",
            "trials_worse_than_ellis",
            "mpz_mean_hamming_per_edge",
            "n_agents_correct_fraction",
            "selected_err_a_rank_mean",
            "selected_in_best_20pct_fraction",
            "max_edge_rhat",
        ),
        width=26,
    )
    if "alt_reading" in agg:
        a = agg["alt_reading"]
        print(
            f"  other A_simp reading (sensors_only={a['sensors_only']}): n_agents correct "
            f"{a['n_agents_correct_fraction']:.3g}, mean Err_A rank {a['selected_err_a_rank_mean']:.3g}, "
            f"mean Hamming {a['mean_hamming_per_edge']:.3g}"
        )
    print_checks(summary.get("checks"))


# the driver, declared once: its command line (main) and a Python entry (DRIVER(config, out) -> summary)
DRIVER = Driver("experiments.topology", __doc__, "configs/topology/", resolve_config, run, _report)


def main(argv=None) -> int:
    return DRIVER.main(argv)


if __name__ == "__main__":
    sys.exit(main())
