"""Range-only probabilistic sensor localization (thesis Ch.6) from a YAML config.

    python -m experiments.pslp configs/pslp/default.yaml [--out DIR] [--trials N] [--seed S]

Writes to DIR (default ``runs/<config name>``): ``config.resolved.yaml``,
``summary.json``, ``posterior.nc`` (ArviZ, trial 0: ``posterior.position``
with dims chain/draw/node/coord, chains = particles, and a boolean ``beacon``
coordinate; ``sample_stats`` ``lp`` and ``moved_fraction`` per draw;
``constant_data`` ``fixed``, ``anchor_positions``, ``unconnected``,
``final_stage_acceptance``, the all-draw summary ``posterior_mean``, ``posterior_cov``,
``ellipse_90`` and, with a known truth, ``truth`` and ``covered_90``;
``output.posterior_draws: K`` keeps at most K draws per particle, thinned evenly,
and says so in ``posterior.attrs``), and figures
(``fig6_1.png`` stages of trial 0, ``posterior.png``; with several trials
``fig6_3.png``; with ``compare`` ``fig6_2.png``).
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import fields

import numpy as np

from sensorcal_jax.runs.cli import run_driver
from sensorcal_jax.runs.config import ConfigError, merge_defaults, print_aggregate, print_checks
from sensorcal_jax.runs.folder import write_run_folder

# The report prints trial 0's max_split_rhat (split R-hat across the particles over the final stage's draws)
# with its reading, and a warning with the fix above RHAT_WARN.  Data checks (localization.pslp.check_anchoring):
# fewer than 3 or collinear beacons are refused; nodes no reading links to an anchor are named, or with
# algorithm.allow_unconnected: true sampled from the prior box (summary unconnected_nodes).


def _defaults():
    from sensorcal_jax.localization.pslp import PSLPSettings

    algo = {f.name: getattr(PSLPSettings(), f.name) for f in fields(PSLPSettings)}
    algo["name"] = algo.pop("algorithm")
    return {
        "name": None,
        "seed": 0,
        "trials": 1,
        "batch_size": None,
        "data": {
            "file": None,
            "n_sensors": 40,
            "n_beacons": 4,
            "area": 100.0,
            "sensing_range": None,
            "directional": True,
            "beacon_spread": [5.0, 25.0],
            "anchor_layout": "centre",  # centre | grid | random (sim/range_network.py)
            "anchor_fraction": None,  # a number in (0, 1): round(fraction x n_sensors) beacons instead of n_beacons
            "format": "auto",  # dense | sparse | auto (sparse above sim.range_network.SPARSE_ABOVE nodes)
        },
        "measurement": {
            "kind": "gaussian_sqrt",
            "c": None,
            "sigma": None,
            "k": None,
            "sigma_log": None,
            "sigma_db": None,
            "path_loss_exponent": None,
        },
        "algorithm": algo,
        "compare": None,
        "output": {"plots": True, "ideal": True, "posterior_draws": None},
        "targets": {
            "mean_error_max": None,
            "final_initial_ratio_max": None,
            "worst_lt5_min": None,
            "worst_lt5_ideal_sd": None,
            "rmse_over_crlb_max": None,
            "coverage_90_min": None,
            "coverage_90_max": None,
            "iterative_beats_others": None,
        },
    }


def resolve_config(raw: dict) -> dict:
    cfg = merge_defaults(raw, _defaults())
    d = raw.get("data") or {}
    if cfg["data"]["file"] is not None:
        sim_keys = [k for k in d if k not in ("file",)]
        if sim_keys:
            raise ConfigError(f"config: data.file given together with simulator keys {sim_keys}; use one or the other")
        if cfg["trials"] != 1:
            raise ConfigError("config: trials must be 1 when data.file names one network")
    if not isinstance(cfg["trials"], int) or cfg["trials"] < 1:
        raise ConfigError(f"config: trials must be a positive integer, got {cfg['trials']!r}")
    if not isinstance(cfg["seed"], int):
        raise ConfigError(f"config: seed must be an integer, got {cfg['seed']!r}")
    for k in ("plots", "ideal"):
        if not isinstance(cfg["output"][k], bool):
            raise ConfigError(f"config: output.{k} must be true or false, got {cfg['output'][k]!r}")
    pd = cfg["output"]["posterior_draws"]
    if pd is not None and (isinstance(pd, bool) or not isinstance(pd, int) or pd < 1):
        raise ConfigError(
            f"config: output.posterior_draws must be null (keep every draw) or a positive integer "
            f"(the most draws per particle posterior.nc keeps, thinned evenly), got {pd!r}"
        )
    k = cfg["targets"]["worst_lt5_ideal_sd"]
    if k is not None:
        if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k) or k < 0:
            raise ConfigError(f"config: targets.worst_lt5_ideal_sd must be a number >= 0, got {k!r}")
        if not cfg["output"]["ideal"]:
            raise ConfigError(
                "config: targets.worst_lt5_ideal_sd needs output.ideal: true (the exact-sampler "
                "reference it is measured against)"
            )
    if cfg["data"]["file"] is None:
        _check_simulator(cfg["data"])
    if cfg["batch_size"] is not None and (
        isinstance(cfg["batch_size"], bool) or not isinstance(cfg["batch_size"], int) or cfg["batch_size"] < 1
    ):
        raise ConfigError(f"config: batch_size must be null or a positive integer, got {cfg['batch_size']!r}")
    if cfg["compare"] is not None:
        if not isinstance(cfg["compare"], list) or not cfg["compare"]:
            raise ConfigError("config: compare must be a non-empty list of algorithm names")
    return cfg


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_simulator(d):
    """The simulator keys of ``data``, each error naming its key."""
    for k, lo in (("n_sensors", 1), ("n_beacons", 0)):
        if isinstance(d[k], bool) or not isinstance(d[k], int) or d[k] < lo:
            raise ConfigError(f"config: data.{k} must be an integer >= {lo}, got {d[k]!r}")
    if not (_number(d["area"]) and d["area"] > 0):
        raise ConfigError(f"config: data.area must be a number > 0 (the side of the square), got {d['area']!r}")
    if d["sensing_range"] is not None and not (_number(d["sensing_range"]) and d["sensing_range"] > 0):
        raise ConfigError(
            f"config: data.sensing_range must be null (unlimited) or a number > 0, got {d['sensing_range']!r}"
        )
    if not isinstance(d["directional"], bool):
        raise ConfigError(f"config: data.directional must be true or false, got {d['directional']!r}")
    b = d["beacon_spread"]
    if not (isinstance(b, list) and len(b) == 2 and all(_number(x) and x >= 0 for x in b) and b[0] <= b[1]):
        raise ConfigError(f"config: data.beacon_spread must be [lo, hi] with 0 <= lo <= hi, got {b!r}")
    from sensorcal_jax.sim.range_network import ANCHOR_LAYOUTS

    if d["anchor_layout"] not in ANCHOR_LAYOUTS:
        raise ConfigError(
            f"config: data.anchor_layout must be one of {list(ANCHOR_LAYOUTS)}, got {d['anchor_layout']!r}"
        )
    f = d["anchor_fraction"]
    if f is not None and not (_number(f) and 0 < f < 1):
        raise ConfigError(
            f"config: data.anchor_fraction must be null or a number in (0, 1) (beacons = "
            f"round(fraction x n_sensors), at least 3; replaces n_beacons), got {f!r}"
        )
    if d["format"] not in ("dense", "sparse", "auto"):
        raise ConfigError(f"config: data.format must be dense, sparse or auto, got {d['format']!r}")


def _settings(cfg, name=None):
    from sensorcal_jax.localization.pslp import PSLPSettings

    a = dict(cfg["algorithm"])
    a["algorithm"] = name or a.pop("name")
    a.pop("name", None)
    if a.get("frame") is not None:
        a["frame"] = tuple(a["frame"])
    try:
        return PSLPSettings(**a)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"config: algorithm: {e}") from None


def _model(cfg):
    from sensorcal_jax.models.range import MeasurementModel

    m = {k: v for k, v in cfg["measurement"].items() if v is not None}
    try:
        return MeasurementModel.from_config(m)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"config: measurement: {e}") from None


def _problems(cfg, frame):
    from sensorcal_jax.io.ranges import load_ranges, validate_range_data
    from sensorcal_jax.sim import simulate_range_network

    d = cfg["data"]
    if d["file"] is not None:
        return [load_ranges(d["file"], allow_no_anchors=frame is not None)]
    out = []
    for t in range(cfg["trials"]):
        try:
            data = simulate_range_network(
                seed=cfg["seed"] * 100003 + t,
                n_sensors=int(d["n_sensors"]),
                n_beacons=int(d["n_beacons"]),
                area=float(d["area"]),
                sensing_range=d["sensing_range"],
                directional=bool(d["directional"]),
                measurement=_model(cfg),
                beacon_spread=tuple(d["beacon_spread"]),
                anchor_layout=d["anchor_layout"],
                anchor_fraction=d["anchor_fraction"],
                format=d["format"],
            )
        except (TypeError, ValueError) as e:
            raise ConfigError(f"config: data: {e}") from None
        out.append(validate_range_data(data, allow_no_anchors=frame is not None))
    return out


def _run_algorithm(problems, model, settings, seed, batch_size, progress):
    from sensorcal_jax.localization import localize_batch

    bs = batch_size or len(problems)
    posts = []
    for start in range(0, len(problems), bs):
        posts += localize_batch(problems[start : start + bs], model, settings, seed=seed + start, progress=progress)
    return posts


def aggregate(summaries: list[dict]) -> dict:
    """Across-trial statistics of per-trial summaries (those that know the truth)."""
    s = [x for x in summaries if "mean_error" in x]
    if not s:
        return {}
    arr = lambda k: np.array([x[k] for x in s if x.get(k) is not None], float)
    out = {
        "n_trials": len(s),
        "mean_error": float(arr("mean_error").mean()),
        "mean_error_sd": float(arr("mean_error").std(ddof=1)) if len(s) > 1 else 0.0,
        "worst_error_mean": float(arr("worst_error").mean()),
        "worst_lt5_fraction": float(np.mean(arr("worst_error") < 5.0)),
        "coverage_90": float(arr("coverage_90").mean()),
        "coverage_50": float(arr("coverage_50").mean()),
        "rmse": float(math.sqrt(np.mean(arr("rmse") ** 2))),
        "mean_variance_metric": float(arr("mean_variance_metric").mean()),
        "runtime_s": float(arr("runtime_s").sum()),
    }
    if all("crlb_rmse" in x for x in s):
        c = arr("crlb_rmse")
        if np.all(np.isfinite(c)):
            out["crlb_rmse"] = float(math.sqrt(np.mean(c**2)))
            out["rmse_over_crlb"] = out["rmse"] / out["crlb_rmse"]
    if all("ideal_p_worst_lt5" in x for x in s):
        # what an exact sampler would score on the same networks (CRLB Gaussian, box-truncated)
        pw = arr("ideal_p_worst_lt5")
        out["ideal_worst_lt5_expected"] = float(pw.mean())
        out["ideal_worst_lt5_sd"] = float(math.sqrt(np.sum(pw * (1 - pw))) / len(pw))
        out["ideal_mean_error"] = float(arr("ideal_mean_error").mean())
    if all("initial_error" in x for x in s):
        ie = arr("initial_error")
        out["initial_error"] = float(ie.mean())
        out["final_initial_ratio"] = out["mean_error"] / out["initial_error"]
        out["initial_worst_lt5_fraction"] = float(np.mean(arr("initial_worst_error") < 5.0))
    return out


def _ideal(post, seed) -> dict:
    """The exact-sampler reference for one trial (metrics.ideal_posterior_scores), where the truth is known."""
    from sensorcal_jax import metrics

    cr = post.crlb()
    if cr is None or not cr["identifiable"]:
        return {}
    n = post.n_nodes
    area = np.asarray(post.problem.area, float)
    r = metrics.ideal_posterior_scores(
        post.truth, cr, np.tile(area[0], (n, 1)), np.tile(area[1], (n, 1)), threshold=5.0, rng=seed
    )
    return {"ideal_p_worst_lt5": r["p_worst_lt"], "ideal_mean_error": r["mean_error"]}


def _checks(cfg, agg, compare_agg=None):
    t = cfg["targets"]
    checks = {}

    def add(name, value, ok, target):
        checks[name] = {"value": value, "target": target, "pass": bool(ok)}

    if t["mean_error_max"] is not None and "mean_error" in agg:
        add("mean_error", agg["mean_error"], agg["mean_error"] <= t["mean_error_max"], f"<= {t['mean_error_max']}")
    if t["final_initial_ratio_max"] is not None and "final_initial_ratio" in agg:
        v = agg["final_initial_ratio"]
        add("final_initial_ratio", v, v <= t["final_initial_ratio_max"], f"<= {t['final_initial_ratio_max']}")
    if t["worst_lt5_min"] is not None and "worst_lt5_fraction" in agg:
        v = agg["worst_lt5_fraction"]
        add("worst_lt5_fraction", v, v >= t["worst_lt5_min"], f">= {t['worst_lt5_min']}")
    if t["worst_lt5_ideal_sd"] is not None and "worst_lt5_fraction" in agg:
        # at least what an exact sampler scores on the same networks, minus k of its sd (output.ideal)
        k = t["worst_lt5_ideal_sd"]
        v = agg["worst_lt5_fraction"]
        if "ideal_worst_lt5_expected" not in agg:  # some network's CRLB is not identifiable: no reference
            add("worst_lt5_vs_exact_sampler", v, False, f"exact-sampler expectation - {k} sd (not available)")
        else:
            bound = agg["ideal_worst_lt5_expected"] - k * agg["ideal_worst_lt5_sd"]
            add(
                "worst_lt5_vs_exact_sampler",
                v,
                v >= bound,
                f">= exact-sampler expectation {agg['ideal_worst_lt5_expected']:.4f} - {k} sd "
                f"({agg['ideal_worst_lt5_sd']:.4f}) = {bound:.4f}",
            )
    if t["rmse_over_crlb_max"] is not None and "rmse_over_crlb" in agg:
        v = agg["rmse_over_crlb"]
        add("rmse_over_crlb", v, v <= t["rmse_over_crlb_max"], f"<= {t['rmse_over_crlb_max']}")
    if (t["coverage_90_min"] is not None or t["coverage_90_max"] is not None) and "coverage_90" in agg:
        lo = t["coverage_90_min"] if t["coverage_90_min"] is not None else 0.0
        hi = t["coverage_90_max"] if t["coverage_90_max"] is not None else 1.0
        v = agg["coverage_90"]
        add("coverage_90", v, lo <= v <= hi, f"in [{lo}, {hi}]")
    if t["iterative_beats_others"] and compare_agg and "iterative" in compare_agg:
        it = compare_agg["iterative"]["mean_error"]
        others = {k: v["mean_error"] for k, v in compare_agg.items() if k != "iterative"}
        add(
            "iterative_beats_others",
            {"iterative": it, **others},
            all(it < o for o in others.values()),
            "iterative mean error below every other algorithm at equal proposals",
        )
    return checks


def _error_curve(posts):
    curves = [p.error_curve() for p in posts]
    if not curves or not curves[0]:
        return None
    x = [c[0] for c in curves[0]]
    e = np.array([[v for _, v in c] for c in curves])
    return {"proposals": x, "mean": e.mean(0).tolist(), "sd": e.std(0).tolist()}


def run(cfg: dict, out_dir: str, progress: bool = True) -> dict:
    from sensorcal_jax import plots

    os.makedirs(out_dir, exist_ok=True)
    settings = _settings(cfg)
    model = _model(cfg)
    problems = _problems(cfg, settings.frame)
    write_run_folder(out_dir, config=cfg)
    t0 = time.perf_counter()
    algos = cfg["compare"] or [settings.algorithm]
    if settings.algorithm not in algos:
        algos = [settings.algorithm] + algos
    results = {}
    for name in algos:
        st = _settings(cfg, name)
        results[name] = _run_algorithm(problems, model, st, cfg["seed"], cfg["batch_size"], progress)
    wall = time.perf_counter() - t0
    main = results[settings.algorithm]
    trial_summaries = [p.summary() for p in main]
    if cfg["output"]["ideal"]:
        for t, (p, s) in enumerate(zip(main, trial_summaries)):
            s.update(_ideal(p, cfg["seed"] * 100003 + t))
    summary = dict(trial_summaries[0])
    summary["config_name"] = cfg["name"]
    summary["trials"] = len(main)
    summary["wall_time_s"] = wall
    summary["data_form"] = "sparse" if problems[0].is_sparse else "dense"
    summary["n_readings"] = int(problems[0].n_readings)
    agg = aggregate(trial_summaries)
    if agg:
        summary["aggregate"] = agg
    if len(main) > 1:
        summary["per_trial"] = [
            {k: v for k, v in s.items() if k not in ("posterior_mean", "posterior_cov", "per_sensor_error")}
            for s in trial_summaries
        ]
    compare_agg = None
    if cfg["compare"]:
        compare_agg = {}
        for name, posts in results.items():
            a = aggregate([p.summary() for p in posts])
            a["error_curve"] = _error_curve(posts)
            a["n_proposals"] = posts[0].n_proposals
            compare_agg[name] = a
        summary["compare"] = compare_agg
    checks = _checks(cfg, agg, compare_agg)
    if checks:
        summary["checks"] = checks
    write_run_folder(out_dir, summary=summary)
    main[0].to_netcdf(os.path.join(out_dir, "posterior.nc"), max_draws=cfg["output"]["posterior_draws"])
    if cfg["output"]["plots"]:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        plots.plot_fig6_1_stages(main[0], os.path.join(out_dir, "fig6_1.png"))
        ax = main[0].plot()
        ax.figure.savefig(os.path.join(out_dir, "posterior.png"), dpi=110)
        plt.close(ax.figure)
        if len(main) > 1 and agg:
            plots.plot_fig6_3(main, os.path.join(out_dir, "fig6_3.png"))
        if compare_agg:
            curves = {
                k: (v["error_curve"]["proposals"], v["error_curve"]["mean"], v["error_curve"]["sd"])
                for k, v in compare_agg.items()
                if v.get("error_curve")
            }
            plots.plot_error_curves(curves, os.path.join(out_dir, "fig6_2.png"))
    return summary


def _report(summary, out):
    print(
        f"wrote {out}: {summary['trials']} trial(s), {summary['n_proposals']} proposals/particle, "
        f"{summary['wall_time_s']:.1f} s"
    )
    print_aggregate(
        summary.get("aggregate", {}),
        [
            "mean_error",
            "initial_error",
            "final_initial_ratio",
            "worst_lt5_fraction",
            "ideal_worst_lt5_expected",
            "rmse",
            "crlb_rmse",
            "rmse_over_crlb",
            "coverage_90",
        ],
    )
    _print_rhat(summary)
    if summary.get("unconnected_nodes"):
        print(
            f"  warning: nodes {summary['unconnected_nodes']} reach no anchor through readings "
            "(allow_unconnected): their posterior is the prior box"
        )
    print_checks(summary.get("checks"))


RHAT_WARN = 1.1


def _print_rhat(summary):
    """The largest split R-hat of trial 0, what it means here, and the fix when it is high."""
    r = summary.get("max_split_rhat")
    if r is None:
        return
    print(
        f"  max_split_rhat = {r:.3g} (node {summary.get('max_split_rhat_node')}): split R-hat across the particles, "
        "each particle its own chain started from the previous stage, so ~1 means the particles agree on "
        "the final stage's posterior"
    )
    if not r <= RHAT_WARN:
        print(
            f"  warning: max_split_rhat {r:.3g} > {RHAT_WARN}: the particles have not mixed over the final "
            "stage (some sit in other modes, e.g. a reflection); the posterior spread and coverage may be "
            "wrong.  Fix: a longer final stage (algorithm.final_sweeps, n_draws x thin), or run the core's "
            "split_rhat stop rule (sensorcal_jax.mcmc.runner.stop_rule('split_rhat')) on the final stage"
        )


def main(argv=None):
    return run_driver("python -m experiments.pslp", __doc__, "configs/pslp/", resolve_config, run, _report, argv)


if __name__ == "__main__":
    sys.exit(main())
