"""``experiments.robot`` on a range-only log (kind ``range``): the range-only pipeline, its summary and figures.

Its checks are the config's ``targets`` as a list (``sensorcal_jax.runs.targets``: ``{name, metric, max | min}``
over the summary's keys, e.g. ``sensor_rmse``, ``ate``, ``coverage_95_poses``, ``n_sensors_inside_95``,
``runtime_s``).  The config's ``range_only`` section holds ``localization.robot.range_only.RangeOnlySettings``'s keys
(``keyframe_rows``, ``candidates``, ``n_starts``, ``prior``, ``sampler``); the noise model is the config's
``noise`` (default: Table 7.1 moderate, the nominal odometry model ``RangePrior.odo_scale`` scales).
"""

from __future__ import annotations

import os

from sensorcal_jax.runs.folder import write_run_folder
from sensorcal_jax.runs.targets import check_targets
from sensorcal_jax.runs.warn import add_warning

__all__ = ["run_range", "range_settings"]


def range_settings(cfg):
    from sensorcal_jax.localization.robot.range_only import RangeOnlySettings

    sec = {k: v for k, v in dict(cfg.get("range_only") or {}).items() if k != "__open__"}
    if "candidates" in sec:
        sec["candidates"] = tuple(sec["candidates"])
    try:
        return RangeOnlySettings(**sec)
    except TypeError as e:
        raise ValueError(f"config: range_only: {e}") from None


def run_range(cfg, out, log, noise, progress=True) -> dict:
    from experiments.robot import legacy_targets  # deferred: experiments.robot imports this module
    from sensorcal_jax.localization.robot.range_only import localize_range_robot
    from sensorcal_jax.localization.robot.range_plots import save_figures
    from sensorcal_jax.models.robot import NoiseModel

    os.makedirs(out, exist_ok=True)
    write_run_folder(out, config=cfg)
    noise = noise or log.noise or NoiseModel.table7_1("moderate")
    post = localize_range_robot(log, noise, range_settings(cfg), seed=cfg["seed"])
    summary = post.summary()
    summary["noise"] = noise.to_dict()
    summary["dropped"] = dict(log.dropped)
    summary["notes"] = {k: v for k, v in dict(getattr(log, "notes", {}) or {}).items()}
    if not post.run.converged:
        add_warning(
            summary,
            "not_converged",
            f"max split R-hat {summary['max_split_rhat']:.3f} above the target at max_draws: the chains have not "
            "mixed; the posterior spread and coverage may be wrong",
            summary["max_split_rhat"],
        )
    # the config's targets (a list: runs.targets) against the summary; the Rao-Blackwellized runs' named keys
    # (legacy_targets) name metrics a range-only summary does not have, and are left out
    targets = cfg["targets"]
    specs = targets if isinstance(targets, list) else legacy_targets(targets)
    summary["checks"] = check_targets(specs, summary)
    if cfg["output"]["plots"]:
        save_figures(post, out)
    write_run_folder(out, summary=summary)
    if progress:
        keys = (
            "variant",
            "ate",
            "sensor_rmse",
            "n_sensors_inside_95",
            "coverage_95_poses",
            "max_split_rhat",
            "runtime_s",
        )
        print("  ".join(f"{k} {summary.get(k)}" for k in keys))
    return summary
