"""Thesis Fig. 7.14: PSRF against the number of proposals for the four Ch.7 MCMC variants.

    python -m experiments.robot_mixing configs/robot/fig7_14.yaml [--out DIR] [--trials N] [--seed S]

Variants: odometry blocking (increment moves) or single-component MH on the poses, times sensors
Rao-Blackwellized or sampled with the Eq. 7.3 proposal; always ``block_moves = 0`` (the thesis' sampler).
Every trial simulates one log and runs every variant on it (same seed).  A run's cost is the number of
proposals at the first stop-rule check with max PSRF below the threshold (tuning and burn-in sweeps
included, as ``RobotPosterior.n_proposals`` counts them; no interpolation); a run that never gets there is
censored at its last check.  Writes ``config.resolved.yaml``, ``summary.json`` (per-trial rows, per-variant
median and quartiles, the ratio blocked+RB / single-component, ``checks``) and ``fig7_14.png``.
"""

from __future__ import annotations

import functools
import os
import sys
import time
from dataclasses import dataclass, replace

import numpy as np

from sensorcal_jax.figstyle import legend_right, save_figure
from sensorcal_jax.runs.cli import Driver
from sensorcal_jax.runs.config import ConfigError, print_checks
from sensorcal_jax.runs.folder import write_run_folder
from sensorcal_jax.runs.targets import check_targets

VARIANTS = {"blocked_rb": (True, True), "blocked": (True, False), "single_rb": (False, True), "single": (False, False)}
LABELS = {
    "blocked_rb": "odometry blocking + RB",
    "blocked": "odometry blocking",
    "single_rb": "single-component + RB",
    "single": "single-component MH",
}
_FIXED = ("blocking", "rao_blackwell", "block_moves")  # set by the variant / by the figure, not by the config


def _variants_ok(v) -> bool:
    return isinstance(v, list) and bool(v) and len(set(map(str, v))) == len(v)


@functools.cache
def config_settings():
    """The config of ``experiments.robot_mixing``, declared once (the sampler's keys from ``RobotSettings``
    but those the variants set)."""
    from experiments._robot_config import ROBOT_DOCS, simulate_section
    from sensorcal_jax.localization.robot import RobotSettings
    from sensorcal_jax.runs.settings import Check, from_library, section, setting

    @dataclass(frozen=True)
    class Data:
        """Simulated networks only."""

        simulate: object = section(simulate_section(4, 12), "the simulator's keys")

    Algorithm = from_library(
        "Algorithm", RobotSettings, ROBOT_DOCS, skip=_FIXED, doc="The sampler (``RobotSettings`` but the variants')."
    )

    @dataclass(frozen=True)
    class Output:
        """What the run writes besides the summary."""

        plots: bool = setting(True, "write fig7_14.png (--no-plots: false)")
        full_traces: bool = setting(True, "keep every trial's PSRF trace in summary.json")
        trace_trial: int = setting(0, "the trial whose traces the figure draws (in [0, trials))")

    @dataclass(frozen=True)
    class Targets:
        """The thesis' number checked (summary.json ``checks``)."""

        ratio_max: float | None = setting(
            None,
            "check the median proposals to PSRF < threshold of blocked_rb / single <= this",
            check=Check(kind="number", gt=0, want="a positive number or null"),
        )

    @dataclass(frozen=True)
    class Config:
        """``python -m experiments.robot_mixing CONFIG.yaml``."""

        name: str | None = setting(None, "the run's name; null: the config file's name", kind="str")
        seed: int = setting(0, "the random seed", check=Check(kind="int", min=0, want="a non-negative integer"))
        trials: int = setting(10, "simulated networks", check=Check(kind="int", min=1, want="a positive integer"))
        variants: list = setting(
            list(VARIANTS),
            f"the samplers compared: {' | '.join(VARIANTS)}",
            check=Check(fn=_variants_ok, want="a non-empty list without repeats"),
        )
        data: Data = section(Data, "the data")
        algorithm: object = section(Algorithm, "the sampler")
        output: Output = section(Output, "what is written")
        targets: Targets = section(Targets, "the checks")

    return Config


def resolve_config(raw: dict) -> dict:
    from sensorcal_jax.runs.settings import resolve

    cfg = resolve(raw, config_settings())  # merged with the defaults, then validated (no open sections here)
    t, v = cfg["trials"], cfg["variants"]
    bad = [x for x in v if x not in VARIANTS]
    if bad:
        raise ConfigError(f"config: variants: unknown variant {bad[0]!r} (known: {', '.join(VARIANTS)})")
    tt = cfg["output"]["trace_trial"]
    if isinstance(tt, bool) or not isinstance(tt, int) or not 0 <= tt < t:
        raise ConfigError(f"config: output.trace_trial must be an integer in [0, trials), got {tt!r}")
    try:
        settings(cfg, v[0])
    except ValueError as e:
        raise ConfigError(f"config: algorithm: {e}") from None
    try:
        _simulate(cfg, 0)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"config: data.simulate: {e}") from None
    return cfg


def settings(cfg, variant):
    from sensorcal_jax.localization.robot.sampler import RobotSettings

    b, rb = VARIANTS[variant]
    return RobotSettings(blocking=b, rao_blackwell=rb, block_moves=0, **cfg["algorithm"])


def _simulate(cfg, trial):
    from sensorcal_jax.sim.robot import simulate_robot

    return simulate_robot(seed=cfg["seed"] + trial, **cfg["data"]["simulate"])


def check_proposals(post) -> np.ndarray:
    """Proposals per restart at each stop-rule check of a run (the last equals ``post.n_proposals``)."""
    st = post.settings
    warm = st.tune_windows * st.window_sweeps + st.burn_in
    per_check = st.chunk_draws * st.thin
    k = np.arange(1, len(post.psrf_trace) + 1)
    sites, rem = divmod(post.n_proposals, warm + len(k) * per_check)
    if rem:
        raise ValueError(f"n_proposals {post.n_proposals} is not sweeps x sites (warm-up {warm}, checks {len(k)})")
    return (warm + k * per_check) * sites


def proposals_to_threshold(trace, proposals, threshold) -> tuple[int, bool]:
    """(proposals at the first check with value < threshold, False), or (proposals at the last check, True)
    when no check gets there (censored).  NaN never counts as below."""
    trace, proposals = np.asarray(trace, float), np.asarray(proposals)
    if trace.shape != proposals.shape or trace.size == 0:
        raise ValueError(
            f"trace and proposals must be non-empty and of one length, got {trace.shape}, {proposals.shape}"
        )
    below = np.flatnonzero(trace < threshold)
    return (int(proposals[below[0]]), False) if below.size else (int(proposals[-1]), True)


def _row(post, threshold):
    from sensorcal_jax.mcmc.diagnostics import psrf

    props = check_proposals(post)
    n, cens = proposals_to_threshold(post.psrf_trace, props, threshold)
    st, T = post.settings, post.log.n_steps
    warm = st.tune_windows * st.window_sweeps + st.burn_in
    sites = int(props[0]) // (warm + st.chunk_draws * st.thin)
    row = {
        "proposals": n,
        "censored": cens,
        "proposals_after_warmup": n - warm * sites,
        "psrf_trace": post.psrf_trace,
        "check_proposals": props.tolist(),
        "runtime_s": post.runtime_s,
        "mean_pose_scale": float(np.mean(np.asarray(post.scales)[:T])),
        "mean_pose_acceptance": float(np.mean(post.acceptance[0][:T])),
    }
    if st.rao_blackwell:  # PSRF over the drawn sensors (conditional mean + its Gaussian) instead of the means
        x = post.sensor_samples.reshape(*post.sensor_samples.shape[:2], -1)
        tr = [float(np.max(psrf(x[:, : (i + 1) * st.chunk_draws]))) for i in range(len(props))]
        row["proposals_drawn_sensor_psrf"] = proposals_to_threshold(tr, props, threshold)[0]
    return row


def _stats(rows):
    n = np.array([r["proposals"] for r in rows], float)
    q = np.percentile(n, [25, 50, 75])
    out = {
        "median": float(q[1]),
        "q25": float(q[0]),
        "q75": float(q[2]),
        "censored": int(sum(r["censored"] for r in rows)),
        "n": len(rows),
        "median_after_warmup": float(np.median([r["proposals_after_warmup"] for r in rows])),
        "mean_pose_scale": float(np.median([r["mean_pose_scale"] for r in rows])),
        "runtime_s": float(sum(r["runtime_s"] for r in rows)),
    }
    if "proposals_drawn_sensor_psrf" in rows[0]:
        out["median_drawn_sensor_psrf"] = float(np.median([r["proposals_drawn_sensor_psrf"] for r in rows]))
    out["median_is_lower_bound"] = bool(2 * out["censored"] >= len(rows))  # censored runs sort last
    return out


def run(cfg, out, progress=True) -> dict:
    from sensorcal_jax.localization.robot.optimize import map_estimate
    from sensorcal_jax.localization.robot.sampler import localize_robot, model_of
    from sensorcal_jax.mcmc import runner

    os.makedirs(out, exist_ok=True)
    write_run_folder(out, config=cfg)
    t0 = time.perf_counter()
    st0 = settings(cfg, cfg["variants"][0])
    thr = runner.stop_rule(st0.stop, st0.threshold, chunk_draws=st0.chunk_draws, max_draws=st0.max_draws).threshold
    trials, full = [], {}
    for trial in range(cfg["trials"]):
        log = _simulate(cfg, trial)
        seed = cfg["seed"] + trial
        # one MAP, so every variant draws its path starts alike
        mapres = map_estimate(model_of(log), st0.map_optimizer, st0.map_steps)

        def post(v, log=log, seed=seed, mapres=mapres, **kw):
            return localize_robot(log, replace(settings(cfg, v), **kw), seed=seed, map_result=mapres)

        rows = {v: _row(post(v), thr) for v in cfg["variants"]}
        trials.append({"trial": trial, "seed": seed, "n_sensors": log.n_sensors, "variants": rows})
        if trial == cfg["output"]["trace_trial"] and cfg["output"]["full_traces"]:
            for v in cfg["variants"]:  # same seed, no stop: the same chain, continued to max_draws
                p = post(v, threshold=1.0 + 1e-9)
                full[v] = {"proposals": check_proposals(p).tolist(), "psrf": p.psrf_trace}
        if progress:
            print(
                f"trial {trial}: "
                + ", ".join(f"{v} {r['proposals']}{'+' if r['censored'] else ''}" for v, r in rows.items()),
                file=sys.stderr,
            )
    per = {v: _stats([t["variants"][v] for t in trials]) for v in cfg["variants"]}
    summary = {
        "threshold": thr,
        "n_trials": cfg["trials"],
        "variants": per,
        "trials": trials,
        "full_traces": full,
        "runtime_s": time.perf_counter() - t0,
        "checks": {},
    }
    if "blocked_rb" in per and "single" in per:
        summary["ratio"] = per["blocked_rb"]["median"] / per["single"]["median"]
        lb = per["blocked_rb"]["median_is_lower_bound"], per["single"]["median_is_lower_bound"]
        summary["ratio_is"] = "unknown" if lb[0] else ("an upper bound" if lb[1] else "exact")
        summary["ratio_per_trial_median"] = float(
            np.median([t["variants"]["blocked_rb"]["proposals"] / t["variants"]["single"]["proposals"] for t in trials])
        )
        tgt = cfg["targets"]["ratio_max"]
        if tgt is not None:  # target data (sensorcal_jax.runs.targets)
            spec = {"name": "ratio_max", "metric": "ratio", "max": tgt, "target": f"<= {tgt:.4g}"}
            summary["checks"] = check_targets([spec], summary)
    write_run_folder(out, summary=summary)
    if cfg["output"]["plots"]:
        _plot(summary, cfg, out)
    return summary


def figure_mixing(summary, cfg):
    """Fig. 7.14: each variant's max PSRF against proposals (one trial), its median proposals to the threshold
    over the trials (dotted) and the threshold; the legend right of the axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    tr = summary["trials"][cfg["output"]["trace_trial"]]["variants"]
    for v in cfg["variants"]:
        c = summary["full_traces"].get(v) or {"proposals": tr[v]["check_proposals"], "psrf": tr[v]["psrf_trace"]}
        (line,) = ax.plot(c["proposals"], c["psrf"], label=LABELS[v], lw=1.2)
        med = summary["variants"][v]["median"]
        ax.axvline(med, color=line.get_color(), ls=":", lw=1, label=f"{LABELS[v]}: median proposals to threshold")
    stat = {"psrf": "PSRF", "split_rhat": "split R-hat"}[cfg["algorithm"]["stop"]]
    ax.axhline(summary["threshold"], color="k", ls="--", lw=0.8, label=f"threshold: {stat} {summary['threshold']:g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("proposals per restart, tuning and burn-in included (proposals)")
    ax.set_ylabel(f"max {stat} over sensor x, y (ratio)")
    ax.set_title(
        f"how fast each sampler's restarts agree: trial {cfg['output']['trace_trial']}; medians over "
        f"{summary['n_trials']} trials",
        fontsize=8,
    )
    legend_right(ax, fontsize=8)
    fig.tight_layout()
    return fig


def _plot(summary, cfg, out):
    save_figure(figure_mixing(summary, cfg), os.path.join(out, "fig7_14.png"), dpi=120, close=True)


def report(summary, out):
    print(f"wrote {out}/summary.json ({summary['runtime_s']:.0f} s)")
    for v, s in summary["variants"].items():
        lb = " [median is a lower bound]" if s["median_is_lower_bound"] else ""
        print(
            f"  {v:>10s}: median {s['median']:.0f} proposals (IQR {s['q25']:.0f}-{s['q75']:.0f}), "
            f"{s['censored']}/{s['n']} censored{lb}"
        )
    if "ratio" in summary:
        print(f"  ratio blocked_rb / single = {summary['ratio']:.3f} ({summary['ratio_is']})")
    print_checks(summary["checks"])


# the driver, declared once: its command line (main) and a Python entry (DRIVER(config, out) -> summary)
DRIVER = Driver("experiments.robot_mixing", __doc__, "configs/robot/", resolve_config, run, report)


def main(argv=None) -> int:
    return DRIVER.main(argv)


if __name__ == "__main__":
    sys.exit(main())
