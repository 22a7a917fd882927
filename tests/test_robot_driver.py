"""python -m experiments.robot end to end on tiny logs: outputs, file data, bad configs."""

import json

import pytest
import xarray as xr
import yaml
from summary_keys import ROBOT_SUMMARY_KEYS
from test_load_run import ROBOT_TINY

from experiments import robot as driver

# test_load_run.py's tiny log, with the EKF and MAP baselines as well
TINY = {**ROBOT_TINY, "baselines": {"ekf": True, "rbpf": {"particles": [50]}, "map": True, "gtsam": False}}


def _write(tmp_path, cfg, name="c.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(cfg))
    return str(p)


@pytest.mark.slow
def test_driver_writes_summary_posterior_and_figures(tmp_path):
    out = tmp_path / "run"
    assert driver.main([_write(tmp_path, TINY), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    for k in (*ROBOT_SUMMARY_KEYS, "sensor_rmse", "coverage_95", "coverage_90", "baselines"):
        assert k in s, k
    assert set(s["sensor_mean"]) == set(s["sensor_cov"]) and len(s["sensor_mean"]) == s["n_sensors"]
    assert {"ekf", "rbpf_50", "map"} <= set(s["baselines"])
    post = xr.open_dataset(out / "posterior.nc", group="posterior")
    assert post["sensor"].dims == ("chain", "draw", "sensor_id", "coord")
    assert post["pose"].dims == ("chain", "draw", "step", "pose_coord")
    assert (out / "posterior.png").exists() and (out / "psrf.png").exists()
    assert (out / "config.resolved.yaml").exists()
    # Fig. 7.12 (the simulator knows the true path): final configurations relative to the truth
    assert set(s["relative_loglik"]) == {"mcmc", "rbpf_50"} and (out / "fig7_12.png").exists()
    assert all(r["q05"] <= r["median"] <= r["q95"] for r in s["relative_loglik"].values())


@pytest.mark.slow
def test_driver_reads_a_folder(tmp_path):
    from sensorcal_jax.io.robot_files import save_robot_folder
    from sensorcal_jax.sim.robot import simulate_robot

    save_robot_folder(simulate_robot(n_sensors=3, n_steps=6, seed=3), tmp_path / "log")
    cfg = dict(TINY, data={"folder": str(tmp_path / "log")}, noise={"level": "moderate"})
    out = tmp_path / "run"
    assert driver.main([_write(tmp_path, cfg), "--out", str(out), "--quiet", "--no-plots"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["n_sensors"] == 3 and "sensor_rmse_aligned" in s  # a folder's truth is scored after alignment


@pytest.mark.parametrize(
    "bad, msg",
    [
        ({"data": {"folder": "x", "simulate": {"n_steps": 3}}}, "several sources"),
        ({"data": {"mrclam": {"robot": 1}}}, "needs 'path'"),
        ({"algorithm": {"n_restarts": 1}}, "n_restarts"),
        ({"algorithm": {"nonsense": 1}}, "unknown key"),
        ({"noise": {"level": "extreme"}}, "noise level"),
        ({"noise": {"rot_frac": -1}}, "rot_frac"),
        ({"data": {"folder": "x"}, "trials": 2}, "trials must be 1"),
        ({"data": {"mrclam": {"path": "x", "robot": [1, "two"]}}}, "list of integers"),
        ({"data": {"mrclam": {"path": "x", "robot": [1, 2]}}, "trials": 3}, "one trial per robot"),
        ({"targets": {"hausdorff_z_max": 3}}, "targets.hausdorff_z_max"),
        ({"noise_fit": {"odometry": [1, -2]}}, "noise_fit"),
        ({"noise_fit": {"odometry": [1], "range": [2]}}, "noise_fit"),
        ({"noise_fit": {"odometry_bias": [[1.0, 1.0]]}}, "noise_fit.odometry_bias"),
        ({"noise_fit": {"odometry_bias": [1.0, 0.9]}}, "noise_fit.odometry_bias"),
        ({"noise_fit": {"odometry_bias": [[-1, 0.5]]}}, "noise_fit.odometry_bias"),
        ({"noise_fit": {"odometry_slip": [[0.05, 0.5]]}}, "noise_fit.odometry_slip"),
        ({"noise_fit": {"odometry_slip": [[1.0, 5]]}}, "noise_fit.odometry_slip"),
        ({"noise_fit": {"odometry_slip": [0.05, 5]}}, "noise_fit.odometry_slip"),
        ({"noise": {"odo_slip_p": 0.1, "odo_bias_sd": 1.0}}, "odo_bias_sd and odo_slip_p"),
    ],
)
def test_bad_configs_get_one_line_errors(tmp_path, capsys, bad, msg):
    assert driver.main([_write(tmp_path, bad), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and msg in err, err


def test_missing_folder_is_named(tmp_path, capsys):
    cfg = dict(TINY, data={"folder": str(tmp_path / "nope")})
    assert driver.main([_write(tmp_path, cfg), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "nope" in capsys.readouterr().err


def test_a_list_of_mrclam_robots_is_one_trial_each():
    cfg = driver.resolve_config({"data": {"mrclam": {"path": "x", "robot": [1, 3, 5]}}})
    assert cfg["trials"] == 3 and cfg["data"]["mrclam"]["robot"] == [1, 3, 5]


def _trial(rmse, gtsam, cov95, z=None):
    t = {
        "sensor_rmse_aligned": rmse,
        "coverage_95": cov95,
        "psrf_max": 1.0,
        "converged": True,
        "runtime_s": 1.0,
        "per_sensor_error": [0.0],
        "baselines": {"gtsam": {"sensor_rmse_aligned": gtsam, "per_sensor_error": [0.0]}},
    }
    if z is not None:
        t["hausdorff"] = {"ekf": {"z": z}}
    return t


def test_checks_hold_in_every_trial():
    targets = dict(
        driver._defaults()["targets"], rmse_over_gtsam_max=1.1, coverage_95_each_min=0.8, hausdorff_z_min={"ekf": 20}
    )
    good, bad = _trial(0.10, 0.10, 0.9, z=25.0), _trial(0.13, 0.10, 0.7, z=5.0)  # bad: 1.3x GTSAM, 70 %, 5 sd
    c = driver._checks(targets, [good, good])
    assert all(v["pass"] for v in c.values()), c
    c = driver._checks(targets, [good, bad])
    assert not c["rmse_over_gtsam_max"]["pass"] and c["rmse_over_gtsam_max"]["value"] == pytest.approx(1.3)
    assert not c["coverage_95_each_min"]["pass"] and c["coverage_95_each_min"]["per_trial"] == [0.9, 0.7]
    assert not c["hausdorff_z_min.ekf"]["pass"] and c["hausdorff_z_min.ekf"]["value"] == 5.0
    c = driver._checks(dict(targets, hausdorff_z_min={"rbpf_20000": 1}), [good])
    assert not c["hausdorff_z_min.rbpf_20000"]["pass"] and "missing" in c["hausdorff_z_min.rbpf_20000"]


def test_evidence_driver_writes_its_grid_and_refuses_bad_factors(tmp_path, capsys):
    from experiments import robot_evidence

    cfg = _write(tmp_path, {"data": TINY["data"]})
    out = tmp_path / "ev"
    assert robot_evidence.main([cfg, "--out", str(out), "--odometry", "1", "4", "--measurement", "1"]) == 0
    doc = json.loads((out / "evidence.json").read_text())
    row = doc["trials"][0]
    assert set(row["log_evidence"]) == {"1,1", "4,1"} and row["best"] in ([1.0, 1.0], [4.0, 1.0])
    assert row["best_minus_given"] >= 0
    assert robot_evidence.main([cfg, "--out", str(out), "--odometry", "0"]) == 2
    assert "must be > 0" in capsys.readouterr().err
    # with the correlated odometry bias crossed in: (0, 0) is the white model, the given one
    assert (
        robot_evidence.main(
            [cfg, "--out", str(out), "--odometry", "1", "--measurement", "1", "--odometry-bias", "0,0", "2,0.9"]
        )
        == 0
    )
    row = json.loads((out / "evidence.json").read_text())["trials"][0]
    assert set(row["log_evidence"]) == {"1,1,0,0", "1,1,2,0.9"} and len(row["best"]) == 4
    assert row["best_minus_given"] >= 0
    assert robot_evidence.main([cfg, "--out", str(out), "--odometry-bias", "1,1"]) == 2
    assert "odometry-bias" in capsys.readouterr().err
    # the slip mixture beside the white model and a bias: six numbers per key, the best model named
    assert (
        robot_evidence.main(
            [cfg, "--out", str(out), "--odometry", "1", "--measurement", "1"]
            + ["--odometry-bias", "2,0.9", "--odometry-slip", "0.05,5"]
        )
        == 0
    )
    row = json.loads((out / "evidence.json").read_text())["trials"][0]
    assert set(row["log_evidence"]) == {"1,1,0,0,0,1", "1,1,2,0.9,0,1", "1,1,0,0,0.05,5"} and len(row["best"]) == 6
    assert row["model"] in ("white", "bias", "slip") and row["model_margin"] >= 0
    assert robot_evidence.main([cfg, "--out", str(out), "--odometry-slip", "0.05,0.5"]) == 2
    assert "odometry-slip" in capsys.readouterr().err


@pytest.mark.slow
def test_noise_fit_runs_every_method_with_the_evidence_choice(tmp_path):
    cfg = dict(TINY, noise_fit={"odometry": [1.0, 3.0], "measurement": [1.0]})
    out = tmp_path / "run"
    assert driver.main([_write(tmp_path, cfg), "--out", str(out), "--quiet", "--no-plots"]) == 0
    s = json.loads((out / "summary.json").read_text())
    k_odo = s["noise_fit"]["best"][0]
    from sensorcal_jax.models.robot import NoiseModel

    base = NoiseModel.table7_1("moderate")
    assert s["noise"]["rot_frac"] == pytest.approx(base.rot_frac * k_odo)
    assert s["noise"]["meas_pos_sd"] == pytest.approx(base.meas_pos_sd)
