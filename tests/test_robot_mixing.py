"""python -m experiments.robot_mixing (Fig. 7.14): proposals-to-threshold extraction, end-to-end run, config errors."""

import json

import numpy as np
import pytest
import yaml

from experiments import robot_mixing as driver

TINY = {
    "trials": 1,
    "variants": ["blocked_rb", "single"],
    "data": {"simulate": {"n_sensors": 2, "n_steps": 3, "noise": "moderate", "kind": "relative_pose"}},
    "algorithm": {
        "tune_windows": 1,
        "window_sweeps": 2,
        "burn_in": 2,
        "chunk_draws": 4,
        "max_draws": 12,
        "map_steps": 100,
    },
    "targets": {"ratio_max": 0.5},
}


def _write(tmp_path, cfg, name="c.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(cfg))
    return str(p)


def test_proposals_to_threshold_on_a_hand_made_trace():
    props = np.array([100, 200, 300, 400, 500])
    assert driver.proposals_to_threshold([3.0, 1.5, 1.19, 1.3, 1.1], props, 1.2) == (300, False)
    assert driver.proposals_to_threshold([3.0, 1.2, 1.25, 1.21, 1.2], props, 1.2) == (500, True)  # 1.2 is not below
    assert driver.proposals_to_threshold([float("nan"), 1.1, 2, 2, 2], props, 1.2) == (200, False)
    assert driver.proposals_to_threshold([1.0], [7], 1.2) == (7, False)
    with pytest.raises(ValueError, match="one length"):
        driver.proposals_to_threshold([1.0, 2.0], [1], 1.2)


class _Post:  # the fields check_proposals reads, with hand-made counts
    def __init__(self, settings, n_checks, sites):
        self.settings, self.psrf_trace = settings, [2.0] * n_checks
        warm = settings.tune_windows * settings.window_sweeps + settings.burn_in
        self.n_proposals = (warm + n_checks * settings.chunk_draws * settings.thin) * sites


def test_check_proposals_counts_warm_up_and_chunks():
    from sensorcal_jax.localization.robot.sampler import RobotSettings

    st = RobotSettings(tune_windows=3, window_sweeps=5, burn_in=7, chunk_draws=10, max_draws=100, thin=2)
    got = driver.check_proposals(_Post(st, 4, 16))
    np.testing.assert_array_equal(got, [(22 + 20 * k) * 16 for k in (1, 2, 3, 4)])
    bad = _Post(st, 4, 16)
    bad.n_proposals += 1
    with pytest.raises(ValueError, match="sweeps x sites"):
        driver.check_proposals(bad)


def _run(tmp_path, full_traces):
    out = tmp_path / "run"
    cfg = dict(TINY, output={"full_traces": full_traces})
    assert driver.main([_write(tmp_path, cfg), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert (out / "config.resolved.yaml").exists() and (out / "fig7_14.png").exists()
    assert set(s["variants"]) == {"blocked_rb", "single"} and s["threshold"] == 1.2
    for v in ("blocked_rb", "single"):
        row = s["trials"][0]["variants"][v]
        props = row["check_proposals"]
        # sites per sweep: T poses (RB) or T poses + n sensors; warm-up 1 x 2 + 2 = 4 sweeps, 4 draws per check
        sites = 3 + (0 if v == "blocked_rb" else s["trials"][0]["n_sensors"])
        assert props == [(4 + 4 * k) * sites for k in range(1, len(props) + 1)]
        below = [p for p, x in zip(props, row["psrf_trace"]) if x < 1.2]
        assert row["proposals"] == (below[0] if below else props[-1]) and row["censored"] == (not below)
        assert row["proposals_after_warmup"] == row["proposals"] - 4 * sites
    assert s["ratio"] == pytest.approx(s["variants"]["blocked_rb"]["median"] / s["variants"]["single"]["median"])
    assert s["ratio_is"] in ("exact", "an upper bound", "unknown")
    assert s["checks"]["ratio_max"]["pass"] == (s["ratio"] <= 0.5)
    assert "median_drawn_sensor_psrf" in s["variants"]["blocked_rb"]
    return s


@pytest.mark.slow
def test_driver_end_to_end_writes_outputs(tmp_path):
    assert _run(tmp_path, full_traces=False)["full_traces"] == {}


@pytest.mark.slow
def test_full_traces_continue_the_stopped_chains(tmp_path):
    s = _run(tmp_path, full_traces=True)
    for v in ("blocked_rb", "single"):
        row, full = s["trials"][0]["variants"][v], s["full_traces"][v]
        n = len(row["psrf_trace"])  # the unstopped rerun is the same chain: its trace extends the stopped one
        np.testing.assert_allclose(full["psrf"][:n], row["psrf_trace"], rtol=1e-6)
        assert len(full["psrf"]) == 3 and full["proposals"][:n] == row["check_proposals"]


@pytest.mark.parametrize(
    "bad,msg",
    [
        ({"variants": ["blocked_rb", "gibbs"]}, "variants: unknown variant 'gibbs'"),
        ({"variants": []}, "variants must be a non-empty list"),
        ({"trials": 0}, "trials must be a positive integer"),
        ({"trials": 2.5}, "trials must be an integer, got float"),  # the shared config type check
        ({"algorithm": {"block_moves": 10}}, "unknown key 'algorithm.block_moves'"),
        ({"algorithm": {"chunk_draws": 2}}, "chunk_draws must be an integer >= 4"),
        ({"trials": 2, "output": {"trace_trial": 2}}, "output.trace_trial"),
        ({"targets": {"ratio_max": -1}}, "targets.ratio_max"),
        ({"data": {"simulate": {"n_sensors": 1}}}, "n_sensors"),
        ({"extra": 1}, "unknown key 'extra'"),
    ],
)
def test_bad_configs_get_one_line_errors(tmp_path, capsys, bad, msg):
    assert driver.main([_write(tmp_path, bad), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and err.startswith(f"error: {_write(tmp_path, bad)}: ") and "\n" not in err


def test_censored_median_is_flagged_as_a_lower_bound():
    rows = [
        {"proposals": p, "censored": c, "proposals_after_warmup": p, "mean_pose_scale": 1.0, "runtime_s": 0.0}
        for p, c in ((10, False), (20, False), (30, True), (30, True))
    ]
    s = driver._stats(rows)
    assert s["median"] == 25 and s["censored"] == 2 and s["median_is_lower_bound"]
    assert not driver._stats(rows[:3])["median_is_lower_bound"]  # median 20: exact
