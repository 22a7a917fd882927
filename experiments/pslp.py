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

import numpy as np

from experiments import _pslp_config, _pslp_rss
from sensorcal_jax.figstyle import save_figure
from sensorcal_jax.runs.cli import Driver
from sensorcal_jax.runs.config import ConfigError, print_aggregate, print_checks
from sensorcal_jax.runs.folder import write_run_folder
from sensorcal_jax.runs.warn import add_warning

# The report prints trial 0's max_split_rhat (split R-hat across the particles over the final stage's draws)
# with its reading; above RHAT_WARN the run adds a warning with the fix to the summary (sensorcal_jax.runs.warn
# prints it once).  Data checks (localization.range.pslp.check_anchoring):
# fewer than 3 or collinear beacons are refused; nodes no reading links to an anchor are named, or with
# algorithm.allow_unconnected: true sampled from the prior box (summary unconnected_nodes).

# the config's declaration (docs/configs.md reads experiments.pslp:settings)
resolve_config, settings = _pslp_config.resolve_config, _pslp_config.settings


def _settings(cfg, name=None):
    from sensorcal_jax.localization.range.settings import PSLPSettings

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
    if m.get("kind") == "rss":
        raise ConfigError(
            "config: measurement.kind rss reads dB, and range data hold distances: for received signal strength "
            "give data.rss, data.utah44 or data.rss_sim (the channel is then sampled, section rss)"
        )
    try:
        return MeasurementModel.from_config(m)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"config: measurement: {e}") from None


def _problems(cfg, frame):
    from sensorcal_jax.io.ranges import load_ranges, validate_range_data
    from sensorcal_jax.sim import simulate_range_network

    d = cfg["data"]
    check = {"allow_no_anchors": frame is not None, "plausible_ratio": d["plausible_ratio"]}
    if d["file"] is not None:
        return [load_ranges(d["file"], **check)]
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
        out.append(validate_range_data(data, **check))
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
    from sensorcal_jax.localization.range import metrics

    cr = post.crlb()
    if cr is None or not cr["identifiable"]:
        return {}
    n = post.n_nodes
    area = np.asarray(post.problem.area, float)
    r = metrics.ideal_posterior_scores(
        post.truth, cr, np.tile(area[0], (n, 1)), np.tile(area[1], (n, 1)), threshold=5.0, rng=seed
    )
    return {"ideal_p_worst_lt5": r["p_worst_lt"], "ideal_mean_error": r["mean_error"]}


def legacy_targets(t: dict) -> list[dict]:
    """The named thresholds of a ``targets:`` mapping (the shipped configs' form) as target data
    (:mod:`sensorcal_jax.runs.targets`); a ``targets:`` list is used as it is."""
    out = []
    for key, metric, op in (
        ("mean_error_max", "mean_error", "max"),
        ("final_initial_ratio_max", "final_initial_ratio", "max"),
        ("worst_lt5_min", "worst_lt5_fraction", "min"),
    ):
        if t.get(key) is not None:
            out.append({"name": metric, "metric": metric, op: t[key]})
    k = t.get("worst_lt5_ideal_sd")
    if k is not None:  # at least what an exact sampler scores on the same networks, minus k of its sd (output.ideal)
        out.append(
            {
                "name": "worst_lt5_vs_exact_sampler",
                "metric": "worst_lt5_fraction",
                "min": {"metric": "ideal_worst_lt5_expected", "sd": "ideal_worst_lt5_sd", "k": k},
                "target": f">= exact-sampler expectation {{ideal_worst_lt5_expected:.4f}} - {k} sd "
                "({ideal_worst_lt5_sd:.4f}) = {bound:.4f}",
                # some network's CRLB is not identifiable: no reference
                "unavailable": f"exact-sampler expectation - {k} sd (not available)",
            }
        )
    if t.get("rmse_over_crlb_max") is not None:
        out.append({"name": "rmse_over_crlb", "metric": "rmse_over_crlb", "max": t["rmse_over_crlb_max"]})
    lo, hi = t.get("coverage_90_min"), t.get("coverage_90_max")
    if lo is not None or hi is not None:
        between = [lo if lo is not None else 0.0, hi if hi is not None else 1.0]
        out.append({"name": "coverage_90", "metric": "coverage_90", "between": between})
    if t.get("iterative_beats_others"):
        out.append(
            {
                "name": "iterative_beats_others",
                "metric": "iterative_beats_others",
                "equals": True,
                "value": "iterative_vs_others",
                "target": "iterative mean error below every other algorithm at equal proposals",
            }
        )
    return out


def _checks(cfg, agg, compare_agg=None):
    """The config's targets checked against the aggregate (and, with ``compare``, the iterative-vs-others
    comparison) by :func:`sensorcal_jax.runs.targets.check_targets`."""
    from sensorcal_jax.runs.targets import check_targets

    t = cfg["targets"]
    values = dict(agg)
    if compare_agg and "iterative" in compare_agg:
        it = compare_agg["iterative"]["mean_error"]
        others = {k: v["mean_error"] for k, v in compare_agg.items() if k != "iterative"}
        values["iterative_vs_others"] = {"iterative": it, **others}
        values["iterative_beats_others"] = all(it < o for o in others.values())
    return check_targets(t if isinstance(t, list) else legacy_targets(t), values)


def _error_curve(posts):
    curves = [p.error_curve() for p in posts]
    if not curves or not curves[0]:
        return None
    x = [c[0] for c in curves[0]]
    e = np.array([[v for _, v in c] for c in curves])
    return {"proposals": x, "mean": e.mean(0).tolist(), "sd": e.std(0).tolist()}


def run(cfg: dict, out_dir: str, progress: bool = True) -> dict:
    from sensorcal_jax.localization.range import plots

    if _pslp_rss.source(cfg) is not None:  # received signal strength: experiments/_pslp_rss.py
        return _pslp_rss.run(cfg, out_dir, progress)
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
            {
                k: v
                for k, v in s.items()
                if k not in ("posterior_mean", "posterior_cov", "per_sensor_error", "sensor_mean", "sensor_cov")
            }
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
    _warn_rhat(summary, trial_summaries, cfg["algorithm"].get("final_rhat"))
    write_run_folder(out_dir, summary=summary)
    main[0].to_netcdf(os.path.join(out_dir, "posterior.nc"), max_draws=cfg["output"]["posterior_draws"])
    if cfg["output"]["plots"]:
        import matplotlib

        matplotlib.use("Agg")

        plots.plot_fig6_1_stages(main[0], os.path.join(out_dir, "fig6_1.png"))
        ax = main[0].plot()
        ax.figure.tight_layout()
        save_figure(ax.figure, os.path.join(out_dir, "posterior.png"), close=True)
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
    if summary.get("kind") == "rss":
        print(f"wrote {out}: {summary['trials']} network(s), {summary['wall_time_s']:.1f} s")
        return _pslp_rss.report(summary)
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


def _warn_rhat(summary, trial_summaries, target=None):
    """The summary's warning when a trial's max_split_rhat is above ``target`` (algorithm.final_rhat; None:
    RHAT_WARN), with the fix (one per run; the value is the worst trial's).  The unconnected nodes are the
    library's own warning (allow_unconnected)."""
    limit = RHAT_WARN if target is None else float(target)
    rh = [s.get("max_split_rhat") for s in trial_summaries]
    bad = [t for t, r in enumerate(rh) if r is not None and not r <= limit]
    if not bad:
        return
    worst = max((rh[t] for t in bad), key=lambda r: r if r == r else math.inf)
    where = f"trial {bad[0]}" if len(trial_summaries) == 1 else f"trial(s) {bad} of {len(trial_summaries)}"
    add_warning(
        summary,
        "max_split_rhat",
        f"max_split_rhat {worst:.3g} > {limit:g} in {where}: the particles have not mixed over the final "
        "stage (some sit in other modes, e.g. a reflection); the posterior spread and coverage may be wrong.  "
        + (
            "Fix: a longer final stage (algorithm.final_sweeps, n_draws x thin), or draw until the particles "
            "agree (algorithm.final_rhat: 1.05, algorithm.final_max_chunks)"
            if target is None
            else "The final stage drew its algorithm.final_max_chunks chunks: raise it, or add whole-network "
            "moves (algorithm.laplace_moves with start map)"
        ),
        worst,
    )


# the driver, declared once: its command line (main) and a Python entry (DRIVER(config, out) -> summary)
DRIVER = Driver("experiments.pslp", __doc__, "configs/pslp/", resolve_config, run, _report)


def main(argv=None) -> int:
    return DRIVER.main(argv)


if __name__ == "__main__":
    sys.exit(main())
