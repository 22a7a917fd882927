"""The RSS runs of ``experiments.pslp``: load or simulate the networks, localize each
(``localization.range.rss_localize``), write the summary, ``posterior.nc`` and the figures, print the report.

Writes to the run folder: ``config.resolved.yaml``; ``summary.json`` (trial 0's summary: ``sensor_mean`` /
``sensor_cov`` by node name, the channel posterior, the variant chosen and every candidate's evidence, and with a
truth ``rmse``, ``coverage_90``, ``crlb_rmse`` and the peers' ``rmse``; with several trials ``aggregate`` and
``per_trial``; the config's ``checks``); ``posterior.nc`` (trial 0: positions and channel); ``rss_map.png``,
``rss_distance.png``."""

from __future__ import annotations

import math
import os
import time
from collections import Counter

import numpy as np

from experiments._pslp_rss_config import rss_settings, source
from sensorcal_jax.runs.config import ConfigError, print_aggregate, print_checks
from sensorcal_jax.runs.folder import write_run_folder
from sensorcal_jax.runs.warn import add_warning

RHAT_WARN = 1.05
_PER_TRIAL_DROP = ("sensor_mean", "sensor_cov", "posterior_mean", "posterior_cov", "covered_90", "rhat_trace")


def problems(cfg: dict) -> list:
    """The RSS networks of the config (one for a folder or Utah44, ``trials`` simulated ones)."""
    from sensorcal_jax.io.rss import load_rss_folder
    from sensorcal_jax.io.rss_utah import load_utah44
    from sensorcal_jax.sim.rss_network import simulate_rss_network

    d, src = cfg["data"], source(cfg)
    try:
        if src == "rss":
            r = d["rss"]
            area = None if r["area"] is None else np.asarray(r["area"], float)
            return [
                load_rss_folder(
                    r["folder"], allow_unconnected=r["allow_unconnected"], max_rss_db=r["max_rss_db"], area=area
                )
            ]
        if src == "utah44":
            return [load_utah44(d["utah44"]["path"], anchors=d["utah44"]["anchors"])]
        s = dict(d["rss_sim"])
        n_nodes, area = int(s.pop("n_nodes")), tuple(float(v) for v in s.pop("area"))
        return [
            simulate_rss_network(seed=cfg["seed"] * 100003 + t, n_nodes=n_nodes, area=area, **s)
            for t in range(cfg["trials"])
        ]
    except (OSError, ValueError) as e:
        raise ConfigError(f"config: data.{src}: {e}") from None


def aggregate(summaries: list[dict]) -> dict:
    """Across-network statistics of the summaries that know the truth."""
    s = [x for x in summaries if x.get("rmse") is not None]
    if not s:
        return {}
    arr = lambda f: np.array([f(x) for x in s], float)
    rmse = arr(lambda x: x["rmse"])
    out = {
        "n_trials": len(s),
        "rmse": float(math.sqrt(np.mean(rmse**2))),
        "coverage_90": float(arr(lambda x: x["coverage_90"]).mean()),
        "ml_rmse": float(math.sqrt(np.mean(arr(lambda x: x["peers"]["ml"]["rmse"]) ** 2))),
        "mds_map_rmse": float(math.sqrt(np.mean(arr(lambda x: x["peers"]["mds_map"]["rmse"]) ** 2))),
        "max_split_rhat": float(arr(lambda x: x["max_split_rhat"]).max()),
        "variants": dict(Counter(x["variant"] for x in s)),
        "runtime_s": float(arr(lambda x: x["runtime_s"]).sum()),
    }
    if all(x.get("crlb_rmse") is not None and np.isfinite(x["crlb_rmse"]) for x in s):
        out["crlb_rmse"] = float(math.sqrt(np.mean(arr(lambda x: x["crlb_rmse"]) ** 2)))
        out["rmse_over_crlb"] = out["rmse"] / out["crlb_rmse"]
    if len(s) > 1:  # the Monte Carlo error of the coverage: nodes are scored independently given the network
        cov = [np.mean(list(x["covered_90"].values())) for x in s]
        out["coverage_90_se"] = float(np.std(cov, ddof=1) / math.sqrt(len(cov)))
    return out


def run(cfg: dict, out_dir: str, progress: bool = True) -> dict:
    from sensorcal_jax.localization.range.rss_localize import localize_rss
    from sensorcal_jax.runs.targets import check_targets

    os.makedirs(out_dir, exist_ok=True)
    settings = rss_settings(cfg)
    probs = problems(cfg)
    write_run_folder(out_dir, config=cfg)
    t0 = time.perf_counter()
    posts = []
    for t, p in enumerate(probs):
        posts.append(localize_rss(p, settings, seed=cfg["seed"] + t))
        if progress and len(probs) > 1:
            print(f"  network {t + 1}/{len(probs)}: {posts[-1].variant.name}, {posts[-1].runtime_s:.1f} s", flush=True)
    summaries = [p.summary() for p in posts]
    summary = dict(summaries[0])
    summary.update(
        config_name=cfg["name"],
        trials=len(posts),
        wall_time_s=time.perf_counter() - t0,
        data_form="rss",
        source=str(getattr(probs[0], "source", "")),
    )
    agg = aggregate(summaries)
    if agg:
        summary["aggregate"] = agg
    if len(posts) > 1:
        summary["per_trial"] = [{k: v for k, v in s.items() if k not in _PER_TRIAL_DROP} for s in summaries]
    t = cfg["targets"]
    if isinstance(t, list):
        values = dict(agg) if agg and len(posts) > 1 else dict(summary)
        checks = check_targets(t, values)
        if checks:
            summary["checks"] = checks
    _warnings(summary)
    write_run_folder(out_dir, summary=summary)
    posts[0].to_netcdf(os.path.join(out_dir, "posterior.nc"), max_draws=cfg["output"]["posterior_draws"])
    if cfg["output"]["plots"]:
        from sensorcal_jax.localization.range.rss_plots import save_rss_figures

        save_rss_figures(posts[0], out_dir)
    return summary


def _warnings(summary: dict) -> None:
    """Trial 0's warnings into the summary (sensorcal_jax.runs.warn prints them once)."""
    r = summary["max_split_rhat"]
    if not summary["converged"] or not r <= RHAT_WARN:
        add_warning(
            summary,
            "max_split_rhat",
            f"split R-hat {r:.3g} > {RHAT_WARN} after rss.max_draws draws: the chains disagree "
            "(e.g. a node in another local mode); the posterior spread and coverage may be wrong.  Fix: a "
            "larger rss.max_draws, or more rss.map_jitter starts",
            r,
        )
    far = (summary.get("prior_box") or {}).get("start_outside")
    if far:
        add_warning(
            summary,
            "start_outside",
            f"the MDS-MAP start puts nodes {far} far outside the prior box "
            f"{summary['prior_box']['area']}: if the anchors do not span the network, give data.rss.area",
        )
    if summary.get("unconnected_nodes"):
        add_warning(
            summary,
            "unconnected",
            f"nodes {summary['unconnected_nodes']} have no reading: their posterior is the prior box",
        )


def report(summary: dict) -> None:
    print(
        f"  RSS: {summary['n_nodes']} nodes, {summary['n_anchors']} anchors, {summary['n_readings']} readings; "
        f"variant {summary['variant']} (largest evidence of {len(summary['evidence'])})"
    )
    ch = summary["channel"]
    print(
        "  channel: " + ", ".join(f"{k} {v['mean']:.3g} +- {v['sd']:.2g}" for k, v in ch.items() if isinstance(v, dict))
    )
    if summary.get("rmse") is not None:
        peers, crlb = summary["peers"], summary.get("crlb_rmse", float("nan"))
        print(
            f"  rmse {summary['rmse']:.3f} m (ML peer {peers['ml']['rmse']:.3f}, "
            f"MDS-MAP {peers['mds_map']['rmse']:.3f}, "
            f"CRLB with the oracle channel {crlb:.3f}); coverage_90 {summary['coverage_90']:.3f}"
        )
    print_aggregate(summary.get("aggregate", {}), ["rmse", "ml_rmse", "crlb_rmse", "rmse_over_crlb", "coverage_90"])
    r = summary["max_split_rhat"]
    shape = f"{summary['n_chains']} chains x {summary['n_draws']} draws"
    print(f"  max_split_rhat {r:.3g} over every free coordinate, {shape}")
    print_checks(summary.get("checks"))
