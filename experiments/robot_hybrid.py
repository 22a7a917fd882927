"""The MCMC-corrected EKF against the plain EKF (thesis Ch.7 §4, Fig. 7.16) from a YAML config.

    python -m experiments.robot_hybrid configs/robot/fig7_16.yaml [--out DIR] [--trials N] [--seed S]

Each trial simulates a log (``data.simulate``, seed ``seed + trial``), runs the plain EKF and the corrected EKF
(:func:`sensorcal_jax.localization.robot.ekf_mcmc.corrected_ekf`, MCMC every ``every_k`` steps, seed ``seed + trial``)
and scores both at every step: the mean Euclidean error (m) of the sensors seen so far.  Writes to DIR
(default ``runs/<config name>``): ``config.resolved.yaml``; ``summary.json`` (per-trial final errors of both,
the fraction of trials where the corrected one is lower, the paired difference with its standard error, the
trial-mean error at every step for both, least-squares slopes of that mean against the step over
``[slope_from, T]`` (per trial too), ``checks`` for the two target statements, runtimes); ``traces.npz``
(every trial's two error traces); ``fig7_16.png`` (mean error against step, bands of one standard error of
the mean over trials, correction steps marked).
"""

from __future__ import annotations

import functools
import math
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from sensorcal_jax.figstyle import legend_right, save_figure
from sensorcal_jax.runs.cli import Driver
from sensorcal_jax.runs.config import ConfigError, print_checks
from sensorcal_jax.runs.folder import write_run_folder
from sensorcal_jax.runs.targets import check_targets


@functools.cache
def config_settings():
    """The config of ``experiments.robot_hybrid``, declared once (the MCMC correction's keys from
    ``localization.robot.ekf_mcmc.DEFAULT_SETTINGS``, a ``RobotSettings``)."""
    from experiments._robot_config import ROBOT_DOCS, simulate_section
    from sensorcal_jax.localization.robot.ekf_mcmc import DEFAULT_SETTINGS
    from sensorcal_jax.runs.settings import from_library, section, setting

    @dataclass(frozen=True)
    class Data:
        """Simulated networks only."""

        simulate: object = section(simulate_section(10, 100, check_steps=True), "the simulator's keys")

    Algorithm = from_library(
        "Algorithm", DEFAULT_SETTINGS, ROBOT_DOCS, doc="The MCMC correction's sampler (``ekf_mcmc.DEFAULT_SETTINGS``)."
    )

    @dataclass(frozen=True)
    class Output:
        """What the run writes besides the summary."""

        plots: bool = setting(True, "write the PNG figures (--no-plots: false)")

    @dataclass(frozen=True)
    class Targets:
        """The thesis' claims checked (summary.json ``checks``)."""

        final_error_below_ekf: bool = setting(True, "check the corrected mean final error < the EKF's", null=False)
        slope_below_ekf: bool = setting(True, "check the corrected error grows more slowly than the EKF's", null=False)

    @dataclass(frozen=True)
    class Config:
        """``python -m experiments.robot_hybrid CONFIG.yaml``."""

        name: str | None = setting(None, "the run's name; null: the config file's name", kind="str")
        seed: int = setting(0, "the random seed", min=0)
        trials: int = setting(30, "simulated networks", min=1)
        every_k: int = setting(10, "an MCMC correction of the EKF every k steps", min=1)
        data: Data = section(Data, "the data")
        algorithm: object = section(Algorithm, "the MCMC correction")
        slope_from: int | None = setting(
            None, "first step of the slope fit; null: every_k (from the first correction on)"
        )
        output: Output = section(Output, "what is written")
        targets: Targets = section(Targets, "the checks")

    return Config


def resolve_config(raw: dict) -> dict:
    from sensorcal_jax.runs.settings import resolve

    cfg = resolve(raw, config_settings())  # merged with the defaults, then validated (no open sections here)
    T = cfg["data"]["simulate"]["n_steps"]
    if cfg["slope_from"] is None:
        cfg["slope_from"] = cfg["every_k"]
    sf = cfg["slope_from"]
    if isinstance(sf, bool) or not isinstance(sf, int) or not 0 <= sf <= T - 1:
        raise ConfigError(f"config: slope_from must be an integer in [0, n_steps - 1 = {T - 1}], got {sf!r}")
    try:
        settings(cfg)
    except ValueError as e:
        raise ConfigError(f"config: {e}") from None
    return cfg


def settings(cfg):
    from sensorcal_jax.localization.robot.sampler import RobotSettings

    st = RobotSettings(**cfg["algorithm"])
    for k in ("blocking", "rao_blackwell"):
        if not getattr(st, k):
            raise ValueError(f"settings.{k} must be true for the corrected EKF")
    return st


def slope(steps, values) -> float:
    """Least-squares slope of values against steps (NaNs dropped)."""
    x, y = np.asarray(steps, float), np.asarray(values, float)
    ok = np.isfinite(y)
    x, y = x[ok], y[ok]
    return float(np.sum((x - x.mean()) * (y - y.mean())) / np.sum((x - x.mean()) ** 2))


def _paired(a, b) -> dict:
    """Mean of a - b over trials, its standard error and the z = mean / se."""
    d = np.asarray(a, float) - np.asarray(b, float)
    se = float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else float("nan")
    mean = float(d.mean())
    return {"mean": mean, "se": se, "z": mean / se if se and se > 0 else float("nan")}


def run(cfg, out, progress=True) -> dict:
    from sensorcal_jax.localization.robot.ekf_mcmc import corrected_ekf
    from sensorcal_jax.sim.robot import simulate_robot

    os.makedirs(out, exist_ok=True)
    write_run_folder(out, config=cfg)
    st, k, sf = settings(cfg), cfg["every_k"], cfg["slope_from"]
    t_all = time.perf_counter()
    rows, ekf_tr, cor_tr = [], [], []
    for trial in range(cfg["trials"]):
        seed = cfg["seed"] + trial
        log = simulate_robot(seed=seed, **cfg["data"]["simulate"])
        res = corrected_ekf(log, k, settings=st, seed=seed)
        steps = np.arange(log.n_steps + 1)
        ekf_tr.append(res.ekf_error_trace)
        cor_tr.append(res.error_trace)
        rows.append(
            {
                "trial": trial,
                "seed": seed,
                "n_sensors": log.n_sensors,
                "n_steps": log.n_steps,
                "final_error_ekf": res.ekf_final_error,
                "final_error_corrected": res.final_error,
                "last_k_mean_error_ekf": float(np.nanmean(res.ekf_error_trace[-k:])),
                "last_k_mean_error_corrected": float(np.nanmean(res.error_trace[-k:])),
                "slope_ekf": slope(steps[sf:], res.ekf_error_trace[sf:]),
                "slope_corrected": slope(steps[sf:], res.error_trace[sf:]),
                "n_corrections": res.n_corrections,
                "runtime_s": res.runtime_s,
                "mcmc_runtime_s": res.mcmc_runtime_s,
                "ekf_runtime_s": res.ekf_runtime_s,
                "burn_in_sweeps": [c["burn_in_sweeps"] for c in res.corrections],
                "burn_in_at_max": int(
                    sum(c["burn_in_sweeps"] >= st.burn_in - st.burn_in % st.window_sweeps for c in res.corrections)
                ),
                "logdensity_start": [c["logdensity_start"] for c in res.corrections],
                "logdensity_final": [c["logdensity_final"] for c in res.corrections],
            }
        )
        if progress:
            r = rows[-1]
            print(
                f"trial {trial}: {r['n_sensors']} sensors, {r['n_steps']} steps, final error EKF "
                f"{r['final_error_ekf']:.3f} m, corrected {r['final_error_corrected']:.3f} m "
                f"({r['n_corrections']} corrections, {r['runtime_s']:.1f} s)",
                file=sys.stderr,
            )
    runtime = time.perf_counter() - t_all
    summary = _summarise(cfg, rows, np.array(ekf_tr), np.array(cor_tr), runtime)
    np.savez(os.path.join(out, "traces.npz"), ekf=np.array(ekf_tr), corrected=np.array(cor_tr))
    write_run_folder(out, summary=summary)
    if cfg["output"]["plots"]:
        _plot(summary, os.path.join(out, "fig7_16.png"))
    return summary


def _below_ekf(name: str, what: str, target: str) -> dict:
    """The target spec ``corrected_WHAT < ekf_WHAT``, shown by the value ``WHAT_text``."""
    return {
        "name": name,
        "metric": f"corrected_{what}",
        "lt": {"metric": f"ekf_{what}"},
        "value": f"{what}_text",
        "target": target,
    }


def _summarise(cfg, rows, ekf_tr, cor_tr, runtime) -> dict:
    k, sf = cfg["every_k"], cfg["slope_from"]
    fe = np.array([r["final_error_ekf"] for r in rows])
    fc = np.array([r["final_error_corrected"] for r in rows])
    steps = np.arange(ekf_tr.shape[1])
    n = len(rows)
    sem = lambda tr: (np.nanstd(tr, 0, ddof=1) / math.sqrt(n)) if n > 1 else np.full(tr.shape[1], np.nan)
    mean_e, mean_c = np.nanmean(ekf_tr, 0), np.nanmean(cor_tr, 0)
    slopes = {
        "from_step": sf,
        "ekf": slope(steps[sf:], mean_e[sf:]),
        "corrected": slope(steps[sf:], mean_c[sf:]),
        "per_trial_difference": _paired([r["slope_corrected"] for r in rows], [r["slope_ekf"] for r in rows]),
        "fraction_trials_corrected_lower": float(np.mean([r["slope_corrected"] < r["slope_ekf"] for r in rows])),
    }
    final = {
        "ekf_mean": float(fe.mean()),
        "corrected_mean": float(fc.mean()),
        "ekf_median": float(np.median(fe)),
        "corrected_median": float(np.median(fc)),
        "fraction_trials_corrected_lower": float(np.mean(fc < fe)),
        "paired_difference": _paired(fc, fe),
        "last_k_mean": {
            "ekf": float(np.mean([r["last_k_mean_error_ekf"] for r in rows])),
            "corrected": float(np.mean([r["last_k_mean_error_corrected"] for r in rows])),
        },
    }
    # the targets as data (sensorcal_jax.runs.targets) over the numbers above, their readings as the shown values
    values = {
        "corrected_final": final["corrected_mean"],
        "ekf_final": final["ekf_mean"],
        "corrected_slope": slopes["corrected"],
        "ekf_slope": slopes["ekf"],
    }
    specs = []
    if cfg["targets"]["final_error_below_ekf"]:
        values["final_text"] = (
            f"corrected {final['corrected_mean']:.4f} m vs EKF {final['ekf_mean']:.4f} m (mean over {n} "
            f"trials; lower in {final['fraction_trials_corrected_lower']:.0%} of trials; paired difference "
            f"{final['paired_difference']['mean']:+.4f} +- {final['paired_difference']['se']:.4f} m)"
        )
        specs.append(_below_ekf("final_error_below_ekf", "final", "corrected mean final error < EKF's"))
    if cfg["targets"]["slope_below_ekf"]:
        values["slope_text"] = (
            f"corrected {slopes['corrected']:+.5f} m/step vs EKF {slopes['ekf']:+.5f} m/step (steps "
            f"{sf}..{steps[-1]}; per-trial difference {slopes['per_trial_difference']['mean']:+.5f} +- "
            f"{slopes['per_trial_difference']['se']:.5f})"
        )
        specs.append(
            _below_ekf("slope_below_ekf", "slope", "slope of the trial-mean error against the step: corrected < EKF")
        )
    checks = check_targets(specs, values)
    if "slope_below_ekf" in checks and slopes["ekf"] <= 0:
        # the comparison holds or not, but the thesis' premise (the EKF's error grows) fails
        checks["slope_below_ekf"]["reading"] = (
            f"the EKF's mean error does not grow from step {sf} on (slope {slopes['ekf']:+.5f} m/step), so "
            f"'grows more slowly' can only read 'falls faster' here"
        )
    every = list(range(0, len(steps), k)) + ([len(steps) - 1] if (len(steps) - 1) % k else [])
    return {
        "n_trials": n,
        "every_k": k,
        "n_steps": int(steps[-1]),
        "settings": cfg["algorithm"],
        "final_error": final,
        "slope": slopes,
        "mean_error_by_step": {
            "step": steps.tolist(),
            "ekf": mean_e.tolist(),
            "corrected": mean_c.tolist(),
            "ekf_sem": sem(ekf_tr).tolist(),
            "corrected_sem": sem(cor_tr).tolist(),
        },
        "mean_error_every_k": {str(s): {"ekf": float(mean_e[s]), "corrected": float(mean_c[s])} for s in every},
        "checks": checks,
        "trials": rows,
        "runtime_s": runtime,
        "mcmc_runtime_s": float(sum(r["mcmc_runtime_s"] for r in rows)),
        "corrections_at_burn_in_max": int(sum(r["burn_in_at_max"] for r in rows)),
    }


def figure_hybrid(summary):
    """Fig. 7.16: mean sensor error against the path length, EKF and MCMC-corrected EKF, bands of one
    standard error, the correction steps marked; the legend right of the axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = summary["mean_error_by_step"]
    steps = np.asarray(m["step"])
    fig, ax = plt.subplots(figsize=(8.5, 4))
    for key, label, color in (("ekf", "EKF", "tab:blue"), ("corrected", "MCMC-corrected EKF", "tab:red")):
        y, e = np.asarray(m[key]), np.asarray(m[f"{key}_sem"])
        ax.plot(steps, y, color=color, label=f"{label}: mean")
        ax.fill_between(steps, y - e, y + e, color=color, alpha=0.25, lw=0, label=f"{label}: +-1 s.e. of the mean")
    k = summary["every_k"]
    for s in range(k, int(steps[-1]) + 1, k):
        ax.axvline(s, color="0.85", lw=0.6, zorder=0, label=f"MCMC correction (every {k} steps)")
    ax.set_xlabel("robot path length (steps)")
    ax.set_ylabel("mean sensor position error (m)")
    ax.set_title(f"sensor error as the robot drives, {summary['n_trials']} trials", fontsize=9)
    legend_right(ax, fontsize=8)
    fig.tight_layout()
    return fig


def _plot(summary, path):
    save_figure(figure_hybrid(summary), path, dpi=120, close=True)


def report(summary, out):
    print(f"wrote {out}/summary.json")
    f, s = summary["final_error"], summary["slope"]
    print(
        f"  final error (mean over {summary['n_trials']} trials): EKF {f['ekf_mean']:.4f} m, corrected "
        f"{f['corrected_mean']:.4f} m; corrected lower in {f['fraction_trials_corrected_lower']:.0%} of trials"
    )
    print(f"  slope from step {s['from_step']}: EKF {s['ekf']:+.5f} m/step, corrected {s['corrected']:+.5f} m/step")
    print(f"  runtime {summary['runtime_s']:.1f} s (MCMC {summary['mcmc_runtime_s']:.1f} s)")
    print_checks(summary["checks"])


# the driver, declared once: its command line (main) and a Python entry (DRIVER(config, out) -> summary)
DRIVER = Driver("experiments.robot_hybrid", __doc__, "configs/robot/", resolve_config, run, report)


def main(argv=None) -> int:
    return DRIVER.main(argv)


if __name__ == "__main__":
    sys.exit(main())
