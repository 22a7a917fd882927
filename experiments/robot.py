"""Network localization with a mobile robot (thesis Ch.7) from a YAML config.

    python -m experiments.robot configs/robot/default.yaml [--out DIR] [--trials N] [--seed S]

Data (``data:``, one of): the simulator (``simulate: {n_sensors, n_steps, noise, kind, area}``,
the default); an MRCLAM folder (``mrclam: {path, robot, max_sightings, time_window}``); a generic
folder (``folder: PATH``: odometry.csv, sightings.csv[, truth_sensors.csv], see the README).
Writes to DIR (default ``runs/<config name>``): ``config.resolved.yaml``, ``summary.json``
(trial 0's posterior summary with every baseline's scores; with several trials, per-trial rows
and aggregates), ``posterior.nc`` (ArviZ, trial 0) and figures (``posterior.png``: sample clouds
with EKF 3-sigma ellipses and the path; ``psrf.png``: the stop rule's value against draws).
"""

from __future__ import annotations

import os
import sys

import numpy as np

from experiments import _robot_config
from experiments._robot_config import noise_of, resolve_config, settings
from sensorcal_jax.figstyle import legend_right, save_figure
from sensorcal_jax.runs.cli import Driver
from sensorcal_jax.runs.config import print_aggregate
from sensorcal_jax.runs.folder import write_run_folder
from sensorcal_jax.runs.warn import add_warning

config_settings = _robot_config.config_settings  # the declaration, where docs/configs.md reads it
_defaults = _robot_config._defaults  # the resolved defaults (tests read experiments.robot._defaults)


def load_data(cfg, trial: int):
    d = cfg["data"]
    if d["source"] == "mrclam":
        from sensorcal_jax.io.mrclam import load_mrclam

        m = d["mrclam"]
        tw = m.get("time_window")
        robot = m.get("robot", 1)
        return load_mrclam(
            m["path"],
            robot=robot[trial] if isinstance(robot, list) else robot,
            max_sightings=m.get("max_sightings"),
            time_window=None if tw is None else tuple(tw),
        )
    if d["source"] in ("plaza", "folder"):
        return _robot_config.file_log(cfg)
    from sensorcal_jax.sim.robot import simulate_robot

    return simulate_robot(seed=cfg["seed"] + trial, **d["simulate"])


def run(cfg, out, progress=True) -> dict:
    from sensorcal_jax.localization.robot.compare import (
        hausdorff_table,
        noise_evidence_grid,
        run_baselines,
        scaled_noise,
        score_all,
        score_gaussian,
    )
    from sensorcal_jax.localization.robot.sampler import localize_robot
    from sensorcal_jax.models.robot import NoiseModel

    os.makedirs(out, exist_ok=True)
    write_run_folder(out, config=cfg)
    st = settings(cfg)
    trials = []
    for trial in range(cfg["trials"]):
        log = load_data(cfg, trial)
        if log.kind == "range":  # range-only sightings: the range-only pipeline (its own summary)
            from experiments._robot_range import run_range

            return run_range(cfg, out, log, noise_of(cfg), progress)
        noise = noise_of(cfg) or log.noise or NoiseModel()
        fit = None
        if cfg["noise_fit"]:  # empirical Bayes: the noise scale the data prefer, before any method runs
            nf = cfg["noise_fit"]
            fit = noise_evidence_grid(
                log,
                noise,
                nf.get("odometry", [1.0]),
                nf.get("measurement", [1.0]),
                bias=nf.get("odometry_bias"),
                slip=nf.get("odometry_slip"),
            )
            noise = scaled_noise(noise, *fit["best"])
        bar = _bar(progress, f"trial {trial}" if cfg["trials"] > 1 else "MCMC", st)
        post = localize_robot(log, st, noise=noise, seed=cfg["seed"] + trial, progress=bar)
        if bar is not None:
            bar.close()
        base_cfg = {k: v for k, v in cfg["baselines"].items() if v}
        base = run_baselines(log, noise, base_cfg, seed=cfg["seed"] + trial, map_result=post.map_result)
        summ = post.summary()
        summ["noise"] = noise.to_dict()
        if fit is not None:
            summ["noise_fit"] = fit
        summ["baselines"] = score_all(log, base, cfg["output"]["levels"])
        missing = [lv for lv in cfg["output"]["levels"] if f"coverage_{int(round(lv * 100))}" not in summ]
        if log.truth_sensors is not None and missing:  # summary() scores the 95% level; the other levels here
            summ.update(
                {k: v for k, v in score_gaussian(log, post.mean, post.cov, missing).items() if k.startswith("coverage")}
            )
        if cfg["hausdorff"]:
            summ["hausdorff"] = hausdorff_table(post.flat_sensors, base, seed=cfg["seed"] + trial)
        rel = _relative_logliks(log, noise, post, base, cfg["seed"] + trial)
        if rel:
            summ["relative_loglik"] = {k: _quantiles(v) for k, v in rel.items()}
        trials.append(summ)
        if trial == 0:
            post.to_netcdf(os.path.join(out, "posterior.nc"))
            if cfg["output"]["plots"]:
                _plots(post, base, out)
                if rel:
                    _plot_relative_loglik(rel, out)
        if progress:
            _print_trial(trial, summ)
    summary = dict(trials[0]) if cfg["trials"] == 1 else {"trials": trials, "aggregate": _aggregate(trials)}
    summary["checks"] = _checks(cfg["targets"], trials)
    for t, s in enumerate(trials):  # what --quiet's hidden trial lines said: a stop rule that ran out of draws
        if not s["converged"]:
            add_warning(
                summary,
                "not_converged",
                f"trial {t}: NOT converged: {s['stop_rule']} {s['psrf_max']:.3f} is above its threshold after "
                f"{s['n_proposals']} proposals (algorithm.max_draws reached); the posterior may not have mixed",
                s["psrf_max"],
            )
    write_run_folder(out, summary=summary)
    return summary


def _relative_logliks(log, noise, post, base, seed) -> dict:
    """Fig. 7.12, where the true path is known: final configurations' log likelihood relative to the truth, per
    method with configurations (the MCMC's kept pose draws with their sensor draws; each RBPF's particles)."""
    from sensorcal_jax.localization.robot.compare import rbpf_configurations, relative_loglik

    if log.truth_poses is None or log.truth_frame != "start":
        return {}
    T1, n = log.n_steps + 1, log.n_sensors
    out = {
        "mcmc": relative_loglik(
            log,
            noise,
            post.pose_samples.reshape(-1, T1, 3),
            post.sensor_samples[:, post.pose_draw_index].reshape(-1, n, 2),
        )
    }
    for name, b in base.items():
        if name.startswith("rbpf_") and "result" in b:
            out[name] = relative_loglik(log, noise, *rbpf_configurations(b["result"], 2000, seed))
    return out


def _quantiles(v) -> dict:
    return {
        "median": float(np.median(v)),
        "q05": float(np.quantile(v, 0.05)),
        "q95": float(np.quantile(v, 0.95)),
        "n": int(np.size(v)),
    }


def figure_relative_loglik(rel):
    """Fig. 7.12: the log likelihood of each method's final configurations, relative to the truth's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 3.5))
    lo = min(np.quantile(v, 0.01) for v in rel.values())
    bins = np.linspace(lo, max(np.max(v) for v in rel.values()), 50)
    for name, v in rel.items():
        ax.hist(v, bins=bins, alpha=0.5, density=True, label=name)
    ax.axvline(0.0, color="k", ls="--", lw=1, label="truth (the true configuration)")
    ax.set_xlabel("log likelihood relative to the truth (nats)")
    ax.set_ylabel("density (1/nat)")
    legend_right(ax, fontsize=8)
    ax.set_title("how likely each method's final configurations are, against the truth", fontsize=9)
    fig.tight_layout()
    return fig


def _plot_relative_loglik(rel, out):
    save_figure(figure_relative_loglik(rel), os.path.join(out, "fig7_12.png"), dpi=120, close=True)


def _bar(progress, desc, st):
    if not progress:
        return None
    from tqdm import tqdm

    bar = tqdm(total=st.max_draws, desc=desc, unit="draw", file=sys.stderr, leave=False)

    def cb(n, value, bar=bar):
        bar.update(n - bar.n)
        bar.set_postfix_str(f"{st.stop} {value:.3f}")

    cb.close = bar.close
    return cb


def _rmse_key(s):
    return "sensor_rmse" if "sensor_rmse" in s else "sensor_rmse_aligned"


def _aggregate(trials) -> dict:
    out = {"n_trials": len(trials), "runtime_s": float(sum(t["runtime_s"] for t in trials))}
    if _rmse_key(trials[0]) not in trials[0]:
        return out
    k = _rmse_key(trials[0])
    out[k] = float(np.mean([t[k] for t in trials]))
    per = {}
    for name in ["mcmc"] + sorted(trials[0]["baselines"]):
        rows = [t if name == "mcmc" else t["baselines"][name] for t in trials]
        if any("skipped" in r for r in rows):
            continue
        for cov in ("coverage_90", "coverage_95"):
            if cov in rows[0]:
                # pooled over trials: fraction of (trial, sensor) pairs covered
                n = np.array([len(r["per_sensor_error"]) for r in rows])
                per.setdefault(name, {})[cov] = float(np.sum([r[cov] * m for r, m in zip(rows, n)]) / n.sum())
        per.setdefault(name, {})[k] = float(np.mean([r[k] for r in rows]))
    out["methods"] = per
    if "relative_loglik" in trials[0]:  # Fig. 7.12 over trials: the median of each trial's median
        out["relative_loglik_median"] = {
            m: float(np.median([t["relative_loglik"][m]["median"] for t in trials]))
            for m in trials[0]["relative_loglik"]
        }
    out["psrf_max"] = float(max(t["psrf_max"] for t in trials))
    out["converged"] = int(sum(bool(t["converged"]) for t in trials))
    return out


def legacy_targets(targets: dict) -> list[dict]:
    """The named thresholds of a ``targets:`` mapping (the shipped configs' form) as target data
    (:mod:`sensorcal_jax.runs.targets`), over the numbers :func:`_target_values` derives."""
    out = []
    for key, cov, op in (
        ("coverage_90_min", "coverage_90", "min"),
        ("coverage_90_max", "coverage_90", "max"),
        ("coverage_95_min", "coverage_95", "min"),
    ):
        if targets[key] is not None:
            out.append({"name": key, "metric": f"methods.mcmc.{cov}", op: targets[key]})
    for key, metric, per_trial, op, sign in (  # every trial's value checked
        ("coverage_95_each_min", "coverage_95_each", "coverage_95_per_trial", "min", ">="),
        ("rmse_over_gtsam_max", "rmse_over_gtsam", "rmse_over_gtsam_per_trial", "max", "<="),
    ):
        t = targets[key]
        if t is not None:
            out.append(
                {
                    "name": key,
                    "metric": metric,
                    op: t,
                    "target": f"{sign} {t} in every trial",
                    "extra": {"per_trial": per_trial},
                }
            )
    for key, op, sym in (("hausdorff_z_max", "max", "<="), ("hausdorff_z_min", "gt", ">")):
        for name, t in (targets[key] or {}).items():
            out.append(
                {
                    "name": f"{key}.{name}",
                    "metric": f"{key}.{name}",
                    op: t,
                    "target": f"{sym} {t} sd",
                    "if_missing": {
                        "target": f"{sym} {t}",
                        "missing": "no Hausdorff score (hausdorff: true and the baseline run?)",
                    },
                }
            )
    if targets["psrf_max"] is not None:
        out.append({"name": "psrf_max", "metric": "psrf_max", "lt": targets["psrf_max"]})
    return out


def _target_values(trials) -> dict:
    """The aggregate and the per-trial numbers the targets read (worst trial, every trial's value)."""
    values = _aggregate(trials)
    values.setdefault("psrf_max", trials[0]["psrf_max"])
    if all("coverage_95" in tr for tr in trials):
        per = [float(tr["coverage_95"]) for tr in trials]
        values["coverage_95_each"], values["coverage_95_per_trial"] = min(per), per
    k = _rmse_key(trials[0])
    if all(k in tr.get("baselines", {}).get("gtsam", {}) for tr in trials):
        per = [float(tr[k] / tr["baselines"]["gtsam"][k]) for tr in trials]  # every trial (e.g. every robot)
        values["rmse_over_gtsam"], values["rmse_over_gtsam_per_trial"] = max(per), per
    for key, pick in (("hausdorff_z_max", max), ("hausdorff_z_min", min)):
        names = {n for tr in trials for n in tr.get("hausdorff", {})}
        for name in names:
            zs = [tr.get("hausdorff", {}).get(name, {}).get("z") for tr in trials]
            if all(z is not None for z in zs):
                values[f"{key}.{name}"] = float(pick(zs))
    return values


def _checks(targets, trials) -> dict:
    """The config's targets (a list, or the named thresholds) checked by
    :func:`sensorcal_jax.runs.targets.check_targets` against :func:`_target_values`."""
    from sensorcal_jax.runs.targets import check_targets

    specs = targets if isinstance(targets, list) else legacy_targets(targets)
    return check_targets(specs, _target_values(trials))


def figure_posterior(post, base):
    """posterior.png: the sample clouds, the EKF's 3-sigma ellipses (when the EKF ran) and the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 7))
    post.plot(ax=ax, ekf=base.get("ekf", {}).get("result"))
    fig.tight_layout()
    return fig


def figure_psrf(post):
    """psrf.png: the stop rule's value at each check against the draws per restart, and its threshold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.5))
    st = post.settings
    name = {"psrf": "PSRF", "split_rhat": "split R-hat"}[st.stop]
    ax.plot(np.arange(1, len(post.psrf_trace) + 1) * st.chunk_draws, post.psrf_trace, "o-", label=f"max {name}")
    threshold = st.threshold or (1.2 if st.stop == "psrf" else 1.01)
    ax.axhline(threshold, color="r", ls="--", label=f"stop below {threshold:g}")
    ax.set_xlabel("draws per restart (draws)")
    ax.set_ylabel(f"max {name} over sensor x, y (ratio)")
    ax.set_title("convergence check: do the restarts agree?", fontsize=9)
    legend_right(ax, fontsize=8)
    fig.tight_layout()
    return fig


def _plots(post, base, out):
    save_figure(figure_posterior(post, base), os.path.join(out, "posterior.png"), dpi=120, close=True)
    save_figure(figure_psrf(post), os.path.join(out, "psrf.png"), dpi=120, close=True)


def _print_trial(trial, s):
    k = _rmse_key(s)
    line = (
        f"trial {trial}: {s['n_steps']} steps, {s['n_sensors']} sensors, {s['stop_rule']} {s['psrf_max']:.3f} "
        f"({'converged' if s['converged'] else 'NOT converged'}) after {s['n_proposals']} proposals, "
        f"{s['runtime_s']:.1f} s"
    )
    if k in s:
        line += f"; MCMC {k} {s[k]:.3f}, coverage_95 {s.get('coverage_95', float('nan')):.2f}"
        for name, b in s["baselines"].items():
            if k in b:
                line += f"; {name} {b[k]:.3f}"
    print(line, file=sys.stderr)


def report(summary, out):
    print(f"wrote {out}/summary.json")
    agg = summary.get("aggregate")
    if agg:
        print_aggregate(agg, [k for k in agg if isinstance(agg[k], float)])
        for name, row in agg.get("methods", {}).items():
            print(f"  {name:>12s}: " + ", ".join(f"{k} {v:.3f}" for k, v in row.items()))
    for k, c in summary.get("checks", {}).items():
        print(f"  check {k}: {'PASS' if c['pass'] else 'FAIL'} ({c['value']:.4g}, target {c['target']})")


# the driver, declared once: its command line (main) and a Python entry (DRIVER(config, out) -> summary)
DRIVER = Driver("experiments.robot", __doc__, "configs/robot/", resolve_config, run, report)


def main(argv=None) -> int:
    return DRIVER.main(argv)


if __name__ == "__main__":
    sys.exit(main())
