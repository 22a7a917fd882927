"""Topological mapping with weak sensory data (thesis Ch.5) from a YAML config.

    python -m experiments.exploration configs/exploration/default.yaml [--out DIR] [--trials N] [--seed S]
                                      [--workers W] [--no-plots] [--quiet]

``experiment`` selects what is run (all keys are shared; unknown keys are errors):

* ``single`` -- ``trials`` explorations of one setting (a random world per
  trial, or ``world.file`` explored from a different random start per trial)
  with ``search.method`` beam | dst | unbounded | doubling.  Writes
  ``summary.json`` (trial 0's ``solved``, ``true_rank``, ``coverage_step``,
  ``max_models``, ``runtime_s``, ...; with several trials ``aggregate`` and
  ``per_trial``), ``hypotheses.json`` (trial 0's kept models, ranked) and
  ``top_models.png`` (Fig. 5.6 style: wrong edges dotted red).
* ``sweep`` -- fraction of trials solved along ``sweep.x`` (edge_ratio or n)
  for each panel (``n_nodes`` and its ``strategies``): Figs. 5.7 and 5.9;
  ``sweep.png``.
* ``dst_vs_beam`` -- Table 5.1: per edge ratio, DST (Eq. 5.1) first, its
  memory usage measured, then the weighted search with N = that memory on
  the same trace; ``dst_vs_beam.png``.
* ``doubling`` -- Table 5.3: per edge ratio and strategy, N = 1, 2, 4, ...
  until solved or N > ``search.n_max``; effort N x |O|; ``doubling.png``.
* ``tree_growth`` -- Table 5.2 / Fig. 5.11: the un-pruned tree grown until
  it holds ``search.stop_at`` models; node coverage and model size / coverage;
  ``model_sizes.png``.
* ``cover_time`` -- Fig. 5.12: steps to edge coverage per strategy along
  ``sweep.x: n_nodes``; ``cover_time.png``.

Every output directory also gets ``config.resolved.yaml``.  ``targets`` become
``checks`` in ``summary.json``: ``solved_min`` (single: a fraction; sweep: a list
of ``{n_nodes, x, min}``), ``runtime_max_s``, ``weighted_ge_dst`` and
``weighted_not_worse_p`` (dst_vs_beam: the one-sided exact McNemar test of
"weighted worse" does not reject at that level), and ``not_reproduced``
(check name -> reading: a thesis figure reported as not reproduced; its check
keeps its verdict and carries the reading).  The trials and their seeds are
:mod:`sensorcal_jax.exploration.trials`' (the same worlds and starts for every
strategy and N: common random numbers).
"""

from __future__ import annotations

import math
import os
import sys
import time

from experiments import _exploration_config
from experiments._exploration_config import resolve_config
from sensorcal_jax.exploration import trials
from sensorcal_jax.runs.cli import Driver
from sensorcal_jax.runs.config import print_checks
from sensorcal_jax.runs.folder import write_run_folder
from sensorcal_jax.runs.targets import check_targets

settings = _exploration_config.settings  # the declaration, where docs/configs.md reads it


def _call(args):
    from sensorcal_jax.exploration.trials import TRIALS

    kind, p = args
    return TRIALS[kind](p)


def _map(kind, params, workers, progress, desc):
    items = [(kind, p) for p in params]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(items), desc=desc, mininterval=1.0)
    out = []
    if workers == 1 or len(items) == 1:
        for it in items:
            out.append(_call(it))
            if bar:
                bar.update()
    else:
        import multiprocessing as mp

        # fork is fast, but unsafe once a multithreaded library (JAX) is loaded in this
        # process (e.g. under pytest); then start the workers from a clean forkserver
        ctx = mp.get_context("forkserver" if "jax" in sys.modules else "fork")
        with ctx.Pool(workers) as pool:
            for r in pool.imap(_call, items, chunksize=1):
                out.append(r)
                if bar:
                    bar.update()
    if bar:
        bar.close()
    return out


def _trials(kind, cfg, jobs, progress, desc):
    """Run every trial of every cell: ``jobs[key]`` holds the job parameters of cell ``key``."""
    params = [dict(j, key=key, seed=cfg["seed"], trial=t) for key, j in enumerate(jobs) for t in range(cfg["trials"])]
    return _map(kind, params, cfg["workers"], progress, desc)


# ---- experiments -----------------------------------------------------------------------------------------------
def _label(spec):
    return f"LBE (p={spec['p']:g})" if spec["name"] == "lbe" else spec["name"].upper()


def _check(value, target, ok):
    return {"value": value, "target": target, "pass": bool(ok)}


def run_single(cfg, out_dir, progress):
    w = cfg["world"]
    params = [
        {
            "seed": cfg["seed"],
            "trial": t,
            "world_file": w["file"],
            "n_nodes": w["n_nodes"],
            "edge_ratio": w["edge_ratio"],
            "strategy": cfg["strategy"],
            "run": cfg["run"],
            "search": cfg["search"],
            "keep": t == 0,
        }
        for t in range(cfg["trials"])
    ]
    first = trials.single_trial(params[0])
    rest = _map("single", params[1:], cfg["workers"], progress, "trials") if len(params) > 1 else []
    summaries = [first[0]] + [r[0] for r in rest]
    # the trial whose hypotheses and figure are written (top-level fields of summary.json describe it)
    shown = cfg["output"]["plot_trial"]
    if shown == "first_solved":
        shown = next((s["trial"] for s in summaries if s["solved"]), 0)
    mr = first[1] if shown == 0 else trials.single_trial(dict(params[shown], keep=True))[1]
    summary = dict(
        summaries[shown], shown_trial=shown, config_name=cfg["name"], experiment="single", trials=len(summaries)
    )
    if len(summaries) > 1:
        summary["aggregate"] = trials.aggregate_trials(summaries)
        summary["per_trial"] = summaries
    mr.to_json(os.path.join(out_dir, "hypotheses.json"), limit=cfg["output"]["max_hypotheses"])
    plot = None
    if cfg["output"]["plots"] and mr.exploration.world.positions is not None:
        plot = lambda: mr.plot(os.path.join(out_dir, "top_models.png"), top=cfg["output"]["top_k"])
    t = cfg["targets"]
    frac = summary["aggregate"]["solved_fraction"] if len(summaries) > 1 else float(summary["solved"])
    values = {"solved_fraction": frac, "runtime_s": max(s["runtime_s"] for s in summaries)}
    specs = []
    if t["solved_min"] is not None:
        specs.append({"name": "solved_fraction", "metric": "solved_fraction", "min": t["solved_min"]})
    if t["runtime_max_s"] is not None:
        specs.append({"name": "runtime_s", "metric": "runtime_s", "max": t["runtime_max_s"]})
    return summary, check_targets(specs, values), plot


def run_sweep(cfg, out_dir, progress):
    from sensorcal_jax.exploration import plot_sweep

    sw = cfg["sweep"]
    cells, jobs = [], []
    for pi, pnl in enumerate(sw["panels"]):
        for spec in pnl["strategies"]:
            for x in sw["values"]:
                ratio = x if sw["x"] == "edge_ratio" else pnl["edge_ratio"]
                N = x if sw["x"] == "n" else cfg["search"]["n"]
                cells.append(
                    {
                        "panel": pi,
                        "n_nodes": pnl["n_nodes"],
                        "strategy": _label(spec),
                        "x": x,
                        "edge_ratio": ratio,
                        "n": N,
                    }
                )
                jobs.append(
                    {
                        "n_nodes": pnl["n_nodes"],
                        "edge_ratio": ratio,
                        "strategy": spec,
                        "run": cfg["run"],
                        "n": N,
                        "planar": cfg["search"]["planar"],
                    }
                )
    recs = _trials("cell", cfg, jobs, progress, "sweep trials")
    rows = [dict(c, **trials.solved_row([r for r in recs if r["key"] == key])) for key, c in enumerate(cells)]
    summary = {
        "config_name": cfg["name"],
        "experiment": "sweep",
        "x": sw["x"],
        "trials": cfg["trials"],
        "n": cfg["search"]["n"],
        "planar": cfg["search"]["planar"],
        "results": rows,
        "per_trial": recs,
    }
    specs, values = [], {}
    for tg in cfg["targets"]["solved_min"] or ():
        for r in rows:
            if r["n_nodes"] == tg["n_nodes"] and math.isclose(r["x"], tg["x"]):
                name = f"n{r['n_nodes']}_{r['strategy']}_x{r['x']}"
                values[name] = r["fraction"]
                specs.append({"name": name, "metric": name, "min": tg["min"]})
    checks = check_targets(specs, values)
    plot = (
        (
            lambda: plot_sweep(
                rows, os.path.join(out_dir, "sweep.png"), x=sw["x"], n=cfg["search"]["n"], trials=cfg["trials"]
            )
        )
        if cfg["output"]["plots"]
        else None
    )
    return summary, checks, plot


def run_dst_vs_beam(cfg, out_dir, progress):
    from sensorcal_jax.exploration import mcnemar_worse_p, plot_dst_vs_beam

    sw, t = cfg["sweep"], cfg["targets"]
    jobs = [
        {
            "n_nodes": cfg["world"]["n_nodes"],
            "edge_ratio": x,
            "strategy": cfg["strategy"],
            "run": cfg["run"],
            "search": cfg["search"],
        }
        for x in sw["values"]
    ]
    recs = _trials("dst_vs_beam", cfg, jobs, progress, "DST + weighted trials")
    rows = [trials.dst_row(x, [r for r in recs if r["key"] == key]) for key, x in enumerate(sw["values"])]
    summary = {
        "config_name": cfg["name"],
        "experiment": "dst_vs_beam",
        "strategy": _label(cfg["strategy"]),
        "n_nodes": cfg["world"]["n_nodes"],
        "gamma": cfg["search"]["gamma"],
        "c": cfg["search"]["c"],
        "results": rows,
        "per_trial": recs,
    }
    specs, values = [], {}
    for r in rows:
        if t["weighted_ge_dst"]:
            name = f"weighted_ge_dst_x{r['edge_ratio']}"
            values[name] = {"weighted": r["beam_solved"], "dst": r["dst_solved"]}
            specs.append(
                {
                    "name": name,
                    "metric": f"{name}.weighted",
                    "min": {"metric": f"{name}.dst"},
                    "value": name,
                    "target": "weighted >= DST",
                }
            )
        if t["weighted_not_worse_p"] is not None:
            name = f"weighted_not_worse_x{r['edge_ratio']}"
            pv = mcnemar_worse_p(r["dst_only"], r["beam_only"])
            values[name] = {"dst_only": r["dst_only"], "weighted_only": r["beam_only"], "p": pv}
            specs.append(
                {
                    "name": name,
                    "metric": f"{name}.p",
                    "min": t["weighted_not_worse_p"],
                    "value": name,
                    "target": f"one-sided exact McNemar p >= {t['weighted_not_worse_p']}",
                }
            )
    checks = check_targets(specs, values)
    plot = (
        (lambda: plot_dst_vs_beam(rows, os.path.join(out_dir, "dst_vs_beam.png"))) if cfg["output"]["plots"] else None
    )
    return summary, checks, plot


def run_doubling(cfg, out_dir, progress):
    from sensorcal_jax.exploration import plot_doubling

    sw = cfg["sweep"]
    cells = [(_label(spec), x) for spec in sw["strategies"] for x in sw["values"]]
    jobs = [
        {
            "n_nodes": cfg["world"]["n_nodes"],
            "edge_ratio": x,
            "strategy": spec,
            "run": cfg["run"],
            "search": cfg["search"],
        }
        for spec in sw["strategies"]
        for x in sw["values"]
    ]
    recs = _trials("doubling", cfg, jobs, progress, "doubling trials")
    labels = [_label(s) for s in sw["strategies"]]
    rows = []
    for x in sw["values"]:
        by = {l: {r["trial"]: r for r in recs if r["key"] == key} for key, (l, cx) in enumerate(cells) if cx == x}
        rows.append(trials.doubling_row(x, by, labels, cfg["trials"]))
    summary = {
        "config_name": cfg["name"],
        "experiment": "doubling",
        "n_nodes": cfg["world"]["n_nodes"],
        "n_max": cfg["search"]["n_max"],
        "strategies": labels,
        "results": rows,
        "per_trial": recs,
    }
    plot = (
        (lambda: plot_doubling(rows, labels, os.path.join(out_dir, "doubling.png"))) if cfg["output"]["plots"] else None
    )
    return summary, {}, plot


def run_tree_growth(cfg, out_dir, progress):
    from sensorcal_jax.exploration import plot_model_sizes

    sw = cfg["sweep"]
    jobs = [
        {
            "n_nodes": cfg["world"]["n_nodes"],
            "edge_ratio": cfg["world"]["edge_ratio"],
            "strategy": spec,
            "run": cfg["run"],
            "search": cfg["search"],
        }
        for spec in sw["strategies"]
    ]
    recs = _trials("tree_growth", cfg, jobs, progress, "tree growth trials")
    rows = [
        trials.tree_growth_row(_label(spec), [r for r in recs if r["key"] == key and r["reached"]], cfg["trials"])
        for key, spec in enumerate(sw["strategies"])
    ]
    summary = {
        "config_name": cfg["name"],
        "experiment": "tree_growth",
        "n_nodes": cfg["world"]["n_nodes"],
        "edge_ratio": cfg["world"]["edge_ratio"],
        "stop_at": cfg["search"]["stop_at"],
        "results": rows,
        "per_trial": [{k: v for k, v in r.items() if k != "sizes"} for r in recs],
    }
    first = [next((r for r in recs if r["key"] == k and r["trial"] == 0), None) for k in range(len(sw["strategies"]))]
    plot = (
        (
            lambda: plot_model_sizes(
                first,
                [_label(s) for s in sw["strategies"]],
                cfg["world"]["n_nodes"],
                os.path.join(out_dir, "model_sizes.png"),
            )
        )
        if cfg["output"]["plots"]
        else None
    )
    return summary, {}, plot


def run_cover_time(cfg, out_dir, progress):
    from sensorcal_jax.exploration import plot_cover_time

    sw = cfg["sweep"]
    cells = [{"strategy": _label(spec), "n_nodes": x} for spec in sw["strategies"] for x in sw["values"]]
    jobs = [
        {"n_nodes": x, "edge_ratio": cfg["world"]["edge_ratio"], "strategy": spec, "run": cfg["run"]}
        for spec in sw["strategies"]
        for x in sw["values"]
    ]
    recs = _trials("cover_time", cfg, jobs, progress, "cover-time trials")
    rows = [
        trials.cover_time_row(c, [r["coverage_step"] for r in recs if r["key"] == key]) for key, c in enumerate(cells)
    ]
    summary = {
        "config_name": cfg["name"],
        "experiment": "cover_time",
        "edge_ratio": cfg["world"]["edge_ratio"],
        "max_steps": cfg["run"]["max_steps"],
        "results": rows,
    }
    plot = (lambda: plot_cover_time(rows, os.path.join(out_dir, "cover_time.png"))) if cfg["output"]["plots"] else None
    return summary, {}, plot


RUNNERS = {
    "single": run_single,
    "sweep": run_sweep,
    "dst_vs_beam": run_dst_vs_beam,
    "doubling": run_doubling,
    "tree_growth": run_tree_growth,
    "cover_time": run_cover_time,
}


def _mark_not_reproduced(checks, readings):
    """Attach the reading of each thesis target reported as not reproduced (``targets.not_reproduced``)."""
    for name, text in (readings or {}).items():
        if name not in checks:
            checks[name] = _check(None, f"a check of this run (targets.not_reproduced names {name!r})", False)
        checks[name]["reproduced"] = bool(checks[name]["pass"])
        checks[name]["reading"] = text


def run(cfg: dict, out_dir: str, progress: bool = True) -> dict:
    os.makedirs(out_dir, exist_ok=True)
    write_run_folder(out_dir, config=cfg)
    t0 = time.perf_counter()
    summary, checks, plot = RUNNERS[cfg["experiment"]](cfg, out_dir, progress)
    summary["wall_time_s"] = time.perf_counter() - t0
    summary["workers"] = cfg["workers"]
    _mark_not_reproduced(checks, cfg["targets"]["not_reproduced"])
    if checks:
        summary["checks"] = checks
    write_run_folder(out_dir, summary=summary)  # numbers first: a figure cannot lose them
    if plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        plot()
    return summary


_ROW_LINE = {
    "sweep": lambda r, s: (
        f"n={r['n_nodes']:3d} {r['strategy']:14s} x={r['x']:<6} solved {r['solved']:3d}/"
        f"{r['trials']} mean cover {r['mean_coverage_step'] or float('nan'):8.1f} "
        f"time {r['runtime_s_total']:.1f}s"
    ),
    "dst_vs_beam": lambda r, s: (
        f"ratio {r['edge_ratio']}: DST memory mean {r['dst_memory_mean']:.1f} (median "
        f"{r['dst_memory_median']:.0f}), solved DST {r['dst_solved']} weighted "
        f"{r['beam_solved']} of {r['trials']}"
    ),
    "doubling": lambda r, s: (
        f"ratio {r['edge_ratio']}: "
        + "; ".join(
            f"{l}: solved {r[l]['solved']}, effort {r[l]['mean_effort_common'] or float('nan'):.3g}"
            for l in s["strategies"]
        )
    ),
    "tree_growth": lambda r, s: (
        f"{r['strategy']:14s} coverage {r['node_coverage_mean']:.2f} +/- "
        f"{r['node_coverage_sd'] or 0:.2f}, normalized size {r['normalized_size_mean']:.2f}"
        f" +/- {r['normalized_size_sd'] or 0:.2f}"
    ),
    "cover_time": lambda r, s: (
        f"{r['strategy']:14s} n={r['n_nodes']:3d} mean steps to coverage {r['mean'] or float('nan'):.1f}"
    ),
}


def _print_summary(s, out):
    if s["experiment"] == "single":
        line = (
            f"solved={s['solved']} true_rank={s['true_rank']} coverage_step={s['coverage_step']} "
            f"max_models={s['max_models']} runtime_s={s['runtime_s']:.2f}"
        )
        if "aggregate" in s:
            line += f" | {s['aggregate']['solved']}/{s['aggregate']['n_trials']} trials solved"
        print(line)
    else:
        for r in s["results"]:
            print(_ROW_LINE[s["experiment"]](r, s))
    print_checks(s.get("checks"), indent="")
    print(f"wrote {out}")


# the driver, declared once: its command line (main) and a Python entry (DRIVER(config, out) -> summary)
DRIVER = Driver(
    "experiments.exploration",
    __doc__,
    "configs/exploration/",
    resolve_config,
    run,
    _print_summary,
    workers=True,
    jax=False,
)


def main(argv=None) -> int:
    return DRIVER.main(argv)


if __name__ == "__main__":
    sys.exit(main())
