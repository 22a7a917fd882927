"""The range-only pipeline end to end: a generic folder with range sightings through ``experiments.robot``
(summary keys, scores, figures a reader can read), and what bad input gets."""

import json
import os

import numpy as np
import pytest
from figure_checks import check_figure

from sensorcal_jax.io.robot_files import save_robot_folder
from sensorcal_jax.localization.robot.range_only import RangeOnlySettings, localize_range_robot
from sensorcal_jax.models.robot import NoiseModel
from sensorcal_jax.sim.robot_range import simulate_range_robot

QUICK = {
    "keyframe_rows": 8,
    "candidates": ["gaussian+gaussian+offsets", "student+gaussian+offsets"],
    "n_starts": 1,
    "sampler": {
        "n_chains": 2,
        "tune_windows": 3,
        "tune_window_sweeps": 10,
        "burn_in": 20,
        "chunk_draws": 100,
        "max_draws": 200,
    },
}


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    from experiments import robot

    tmp = tmp_path_factory.mktemp("range")
    log = simulate_range_robot(n_rows=60, seed=1, offsets=(0.4, 0.1, -0.2), sigma=0.1, rate=0.6)
    save_robot_folder(log, tmp / "log")
    cfg = robot.resolve_config(
        {
            "data": {"folder": str(tmp / "log")},
            "noise": {"level": "low"},
            "range_only": QUICK,
            "targets": [{"name": "sensor_rmse_max", "metric": "sensor_rmse", "max": 1.0}],
        }
    )
    summary = robot.run(cfg, str(tmp / "out"), progress=False)
    return log, summary, tmp / "out"


def test_driver_writes_the_range_summary_and_figures(quick_run):
    log, summary, out = quick_run
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["kind"] == "range" and on_disk["variant"] in QUICK["candidates"]
    assert set(on_disk["evidence"]) == set(QUICK["candidates"])
    assert len(on_disk["path_mean"]) == log.n_steps + 1 and on_disk["path_mean"][0] == [0.0, 0.0, 0.0]
    assert set(on_disk["range_offset"]) == set(log.sensor_ids)
    for k in ("ate", "sensor_rmse", "coverage_95_sensors", "coverage_95_poses", "max_split_rhat"):
        assert np.isfinite(on_disk[k]), k
    assert on_disk["sensor_rmse"] < 1.0  # 3 beacons, 0.1 m ranges from a loop: well inside a metre
    assert on_disk["checks"]["sensor_rmse_max"]["pass"]
    for name in ("range_map.png", "range_residuals.png"):
        assert os.path.getsize(out / name) > 10_000


def test_range_figures_are_readable(quick_run):
    import matplotlib

    matplotlib.use("Agg")
    log, _, _ = quick_run
    from sensorcal_jax.localization.robot.range_plots import figure_map, figure_residuals

    st = RangeOnlySettings(**{**QUICK, "candidates": tuple(QUICK["candidates"][:1])})
    post = localize_range_robot(log, NoiseModel.table7_1("low"), st, seed=0)
    for fig, truth in ((figure_map(post), True), (figure_residuals(post), False)):
        assert check_figure(fig, truth=truth)  # asserts the rules itself; returns the legend texts


def test_bad_input_is_refused():
    log = simulate_range_robot(n_rows=30, seed=0)
    with pytest.raises(ValueError, match="kind 'range'"):
        localize_range_robot(
            log.__class__(**{**log.__dict__, "kind": "range_bearing", "z": np.c_[log.z, np.zeros(len(log.z))]}),
            NoiseModel(),
        )
    with pytest.raises(ValueError, match="NoiseModel"):
        localize_range_robot(log, "moderate")
    with pytest.raises(ValueError, match="variant"):
        RangeOnlySettings(candidates=("gaussian",))
    with pytest.raises(ValueError, match="keyframe_rows"):
        RangeOnlySettings(keyframe_rows=0)
    with pytest.raises(ValueError, match="range_only"):
        RangeOnlySettings(sampler={"n_chain": 3})
