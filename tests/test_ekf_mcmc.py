"""The MCMC-corrected EKF (localization/robot/ekf_mcmc.py) and its driver (experiments/robot_hybrid.py).

One short sampler setting (FAST) and one padded shape (4 sensors, 12 steps) serve every MCMC test here, so the
file compiles the correction's program once (about 40 s from an empty compile cache on 2 shared cores)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from sensorcal_jax.localization.robot.ekf import ekf_localize
from sensorcal_jax.localization.robot.ekf_mcmc import corrected_ekf, padded_prefix, sensor_error_trace
from sensorcal_jax.localization.robot.sampler import RobotSettings, model_of
from sensorcal_jax.models import robot as rm
from sensorcal_jax.sim.robot import simulate_robot

FAST = RobotSettings(
    n_restarts=2, tune_windows=0, window_sweeps=2, burn_in=10, chunk_draws=4, max_draws=4, init_spread=0.0
)
FAST_CFG = {
    "n_restarts": 2,
    "tune_windows": 0,
    "window_sweeps": 2,
    "burn_in": 10,
    "chunk_draws": 4,
    "max_draws": 4,
    "init_spread": 0.0,
}


def _log(seed=0, n=4, T=12, kind="relative_pose"):
    log = simulate_robot(n_sensors=n, n_steps=T, noise="moderate", kind=kind, seed=seed)
    if (n, T) == (4, 12):
        assert log.n_sensors == n  # every sensor sighted: one padded shape for the MCMC tests
    return log


@pytest.mark.parametrize("kind", ["relative_pose", "range_bearing"])
def test_every_k_beyond_the_log_is_the_plain_ekf_exactly(kind):
    log = _log(seed=1, n=5, T=15, kind=kind)
    r = corrected_ekf(log, 16)
    plain = ekf_localize(log)
    assert r.n_corrections == 0 and r.correction_steps == () and r.corrections == ()
    for a, b in (
        (r.sensor_mean, plain.sensor_mean),
        (r.sensor_cov, plain.sensor_cov),
        (r.state.mean, plain.state.mean),
        (r.state.cov, plain.state.cov),
        (r.pose_mean, plain.pose_mean),
        (r.sensor_mean_history, plain.sensor_mean_history),
        (r.error_trace, r.ekf_error_trace),
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert r.final_error == r.ekf_final_error and r.mcmc_runtime_s == 0.0


def _prepare64(log, noise):
    return rm.prepare(log.odometry, log.step, log.sensor, log.z, log.kind, log.n_sensors, noise, dtype=jnp.float64)


@jax.jit
def _lp_and_conditional(inc, model):
    cond = rm.sensor_conditional(rm.poses_from_increments(inc), model)
    return rm.rb_logdensity(inc, model), cond[0], cond[1]


@pytest.mark.parametrize("kind", ["relative_pose", "range_bearing"])
def test_padding_leaves_the_prefix_posterior_exact(kind):
    """log p_padded(inc, w_pad) = log p_prefix(inc) + sum log N(w_pad; 0, 1) + const, and the seen sensors'
    conditionals agree: checked on random paths, in float64, at a prefix where some sensors are not yet seen
    (the whole log's case is the correction test's, against the unpadded log)."""
    log = simulate_robot(n_sensors=6, n_steps=20, noise="moderate", kind=kind, seed=3)
    rng = np.random.default_rng(0)
    for t in (3,):
        padded, prefix = padded_prefix(log, t), log.first(t + 1)  # the simulator sights one sensor per pose
        assert padded.n_steps == log.n_steps + 1 and padded.n_sightings == log.n_sightings + log.n_sensors + 1
        assert padded.n_sensors == log.n_sensors + 1 and prefix.n_steps == t
        m = prefix.n_sensors
        assert prefix.sensor_ids == log.sensor_ids[:m]  # sensors numbered by first sighting: same indices
        assert m < log.n_sensors  # unseen sensors: padded sightings
        with jax.enable_x64(True):
            mp, mq = _prepare64(padded, log.noise), _prepare64(prefix, log.noise)
            up, sp = np.asarray(mp.odometry), np.asarray(mp.odometry_sd)
            diffs = []
            for _ in range(4):
                w = rng.standard_normal(up.shape) * 3.0
                inc = up + sp * w
                pad_lp = float(np.sum(-0.5 * w[t:] ** 2 - np.log(sp[t:]) - 0.5 * math.log(2 * math.pi)))
                lp_pad, mean_p, cov_p = _lp_and_conditional(jnp.asarray(inc), mp)
                lp_pre, mean_q, cov_q = _lp_and_conditional(jnp.asarray(inc[:t]), mq)
                diffs.append(float(lp_pad) - pad_lp - float(lp_pre))
                np.testing.assert_allclose(np.asarray(mean_p)[:m], np.asarray(mean_q), atol=1e-10)
                np.testing.assert_allclose(np.asarray(cov_p)[:m], np.asarray(cov_q), rtol=1e-10, atol=1e-14)
            assert np.ptp(diffs) < 1e-7, (t, diffs)  # one constant for every path


def test_a_correction_replaces_the_mean_by_the_final_sample():
    """every_k = T: one correction, after the last step, so the final state is the corrected one."""
    log = _log(seed=0)
    T, n = log.n_steps, log.n_sensors
    r = corrected_ekf(log, T, settings=FAST, seed=0)
    assert r.correction_steps == (T,) and r.n_corrections == 1
    rec = r.corrections[0]
    # the covariance is the EKF's, untouched; steps before the correction are the EKF's
    np.testing.assert_array_equal(np.asarray(r.state.cov), np.asarray(r.ekf.state.cov))
    np.testing.assert_array_equal(r.error_trace[:T], r.ekf_error_trace[:T])
    # the mean holds the final sample: its current pose ...
    mean = np.asarray(r.state.mean, float)
    np.testing.assert_allclose(mean[:2], r.path[T, :2], atol=1e-5)
    assert abs(float(rm.wrap(mean[2] - r.path[T, 2]))) < 1e-5
    np.testing.assert_array_equal(r.path[0], 0.0)
    assert np.abs(r.path - r.ekf.pose_mean).max() > 1e-3  # the MCMC moved the filter's path
    # ... and every sensor's conditional mean given the sample's path, computed on the unpadded log
    model = model_of(log)
    cond = rm.sensor_conditional(jnp.asarray(r.path, jnp.float32), model)
    block = mean[3:].reshape(n, 3)
    np.testing.assert_allclose(block[:, :2], np.asarray(cond[0]), atol=2e-4)
    assert np.max(np.abs(np.asarray(rm.wrap(block[:, 2] - np.asarray(cond[2]))))) < 1e-4
    np.testing.assert_allclose(r.sensor_mean, block[:, :2], atol=1e-6)
    np.testing.assert_allclose(
        r.error_trace[T], np.mean(np.linalg.norm(block[:, :2] - log.truth_sensors, axis=1)), atol=1e-6
    )
    # the record's prefix log densities differ as the unpadded log density of the start and final paths do
    lp = lambda poses: float(rm.rb_logdensity(rm.increments_from_poses(jnp.asarray(poses, jnp.float32), 2), model))
    start_path = r.ekf.pose_mean
    np.testing.assert_allclose(
        rec["logdensity_final"] - rec["logdensity_start"],
        lp(r.path) - lp(start_path),
        atol=0.05 + 1e-5 * abs(lp(start_path)),
    )
    assert rec["chain"] in (0, 1) and 0 <= rec["burn_in_sweeps"] <= FAST.burn_in and 0 < rec["acceptance"] < 1


def test_sensor_error_trace_matches_a_loop():
    log = _log(seed=2, n=5, T=15)
    plain = ekf_localize(log)
    got = sensor_error_trace(log, plain.sensor_mean_history, plain.seen_history)
    for t in range(log.n_steps + 1):
        errs = [
            math.dist(plain.sensor_mean_history[t, i], log.truth_sensors[i])
            for i in range(log.n_sensors)
            if plain.seen_history[t, i]
        ]
        assert got[t] == pytest.approx(sum(errs) / len(errs), rel=1e-12)
    assert sensor_error_trace(replace(log, truth_frame="other"), plain.sensor_mean_history, plain.seen_history) is None


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"every_k": 0}, "every_k"),
        ({"every_k": -3}, "every_k"),
        ({"every_k": 2.5}, "every_k"),
        ({"every_k": True}, "every_k"),
        ({"settings": "fast"}, "settings"),
        ({"settings": RobotSettings(rao_blackwell=False)}, "settings.rao_blackwell"),
        ({"settings": RobotSettings(blocking=False)}, "settings.blocking"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"noise": "moderate"}, "noise"),
    ],
)
def test_bad_arguments_name_the_field(kwargs, field):
    args = {"every_k": 5, **kwargs}
    with pytest.raises(ValueError, match=field):
        corrected_ekf(_log(seed=0), **args)


def test_bad_settings_and_prefixes_name_the_field():
    with pytest.raises(ValueError, match="settings.n_restarts"):
        RobotSettings(n_restarts=1)
    log = _log(seed=0)
    with pytest.raises(ValueError, match="noise"):
        corrected_ekf(replace(log, noise=None), 5)
    for t in (0, log.n_steps + 1, 2.0):
        with pytest.raises(ValueError, match="t must be"):
            padded_prefix(log, t)


def _write(path, cfg):
    path.write_text(yaml.safe_dump(cfg))
    return str(path)


def test_driver_end_to_end(tmp_path):
    from experiments import robot_hybrid

    cfg = {
        "trials": 2,
        "seed": 0,
        "every_k": 5,
        "data": {"simulate": {"n_sensors": 4, "n_steps": 12}},
        "algorithm": FAST_CFG,
    }
    out = tmp_path / "out"
    assert robot_hybrid.main([_write(tmp_path / "tiny.yaml", cfg), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert (out / "fig7_16.png").stat().st_size > 1000 and (out / "config.resolved.yaml").exists()
    assert s["n_trials"] == 2 and len(s["trials"]) == 2 and s["every_k"] == 5
    assert set(s["checks"]) == {"final_error_below_ekf", "slope_below_ekf"}
    assert all(isinstance(c["pass"], bool) for c in s["checks"].values())
    tr = np.load(out / "traces.npz")
    assert tr["ekf"].shape == tr["corrected"].shape == (2, 13)
    np.testing.assert_allclose(s["mean_error_by_step"]["corrected"], tr["corrected"].mean(0), rtol=1e-12)
    # the trial rows are corrected_ekf's own numbers (same seed, same result)
    direct = corrected_ekf(simulate_robot(n_sensors=4, n_steps=12, seed=0), 5, settings=FAST, seed=0)
    row = s["trials"][0]
    assert row["final_error_corrected"] == direct.final_error and row["final_error_ekf"] == direct.ekf_final_error
    assert row["n_corrections"] == 2 and len(row["burn_in_sweeps"]) == 2
    fe = np.array([[t["final_error_ekf"], t["final_error_corrected"]] for t in s["trials"]])
    assert s["final_error"]["fraction_trials_corrected_lower"] == np.mean(fe[:, 1] < fe[:, 0])
    assert s["checks"]["final_error_below_ekf"]["pass"] == bool(fe[:, 1].mean() < fe[:, 0].mean())
    steps = np.arange(5, 13)
    for key in ("ekf", "corrected"):
        want = np.polyfit(steps, np.asarray(s["mean_error_by_step"][key])[5:], 1)[0]
        assert s["slope"][key] == pytest.approx(want, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(
    "patch, field",
    [
        ({"every_k": 0}, "every_k"),
        ({"algorithm": {"rao_blackwell": False}}, "settings.rao_blackwell"),
        ({"algorithm": {"n_restarts": 1}}, "settings.n_restarts"),
        ({"slope_from": 99}, "slope_from"),
        ({"bogus": 1}, "bogus"),
        ({"targets": {"slope_below_ekf": "yes"}}, "targets.slope_below_ekf"),
    ],
)
def test_driver_config_errors_are_one_line(tmp_path, capsys, patch, field):
    from experiments import robot_hybrid

    cfg = {"trials": 1, "every_k": 5, "data": {"simulate": {"n_sensors": 4, "n_steps": 12}}, **patch}
    assert robot_hybrid.main([_write(tmp_path / "bad.yaml", cfg), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and field in err[0]


@pytest.mark.slow
def test_range_bearing_and_spread_starts_correct_the_mean():
    """Range-bearing sightings (another compiled shape) and over-dispersed starts: two corrections, the
    covariance at the end is the one the EKF carried from the last correction, the pose and sensors the sample's."""
    log = _log(seed=4, n=5, T=14, kind="range_bearing")
    st = replace(FAST, init_spread=1.0)
    r = corrected_ekf(log, 7, settings=st, seed=3)
    assert r.correction_steps == (7, 14)
    mean = np.asarray(r.state.mean, float)
    np.testing.assert_allclose(mean[:2], r.path[-1, :2], atol=1e-5)
    cond = rm.sensor_conditional(jnp.asarray(r.path, jnp.float32), model_of(log))
    np.testing.assert_allclose(mean[3:].reshape(-1, 2), np.asarray(cond[0]), atol=2e-4)
    assert np.all(np.isfinite(r.error_trace)) and all(np.isfinite(c["logdensity_final"]) for c in r.corrections)


def test_driver_checks_on_synthetic_traces():
    """The summary's checks, slopes and fractions from known traces (no filter run)."""
    from experiments import robot_hybrid

    cfg = robot_hybrid.resolve_config({"trials": 3, "every_k": 5, "data": {"simulate": {"n_steps": 20}}})
    steps = np.arange(21.0)
    ekf = np.stack([0.1 + 0.02 * steps + 0.01 * i for i in range(3)])  # grows 0.02 m/step
    cor = np.stack([0.1 + 0.005 * steps + 0.02 * i for i in range(3)])  # grows 0.005 m/step
    rows = [
        {
            "final_error_ekf": e[-1],
            "final_error_corrected": c[-1],
            "last_k_mean_error_ekf": e[-5:].mean(),
            "last_k_mean_error_corrected": c[-5:].mean(),
            "slope_ekf": robot_hybrid.slope(steps[5:], e[5:]),
            "slope_corrected": robot_hybrid.slope(steps[5:], c[5:]),
            "mcmc_runtime_s": 1.0,
            "burn_in_at_max": 0,
        }
        for e, c in zip(ekf, cor)
    ]
    s = robot_hybrid._summarise(cfg, rows, ekf, cor, 3.0)
    assert s["slope"]["ekf"] == pytest.approx(0.02) and s["slope"]["corrected"] == pytest.approx(0.005)
    assert s["slope"]["per_trial_difference"]["mean"] == pytest.approx(-0.015)
    assert s["final_error"]["fraction_trials_corrected_lower"] == 1.0
    assert s["checks"]["final_error_below_ekf"]["pass"] and s["checks"]["slope_below_ekf"]["pass"]
    assert "reading" not in s["checks"]["slope_below_ekf"]
    s = robot_hybrid._summarise(cfg, rows, ekf[:, ::-1].copy(), cor, 3.0)  # the EKF's error now falls
    assert not s["checks"]["slope_below_ekf"]["pass"] and "does not grow" in s["checks"]["slope_below_ekf"]["reading"]
    np.testing.assert_allclose(s["mean_error_by_step"]["ekf_sem"], ekf.std(0, ddof=1) / math.sqrt(3), rtol=1e-12)
