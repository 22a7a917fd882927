"""The Ch.7 filters: EKF-SLAM (``localization.robot.ekf``) and the RBPF / FastSLAM (``localization.robot.rbpf``).

Kernels against the NumPy loop references of ``localization.robot.filters_reference`` (float64, same random
numbers), the EKF against the exact Gaussian posterior where the model is linear-Gaussian, the RBPF's
mixture against that exact posterior with many particles, resampling and ESS logic, the RBPF's
importance weights (log-evidence of the two proposals), its ancestry against the model's density, and
input validation.  Logs share shapes (3 sensors, 6 steps, up to 2 sightings a pose) so that programs
compile once per configuration.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sensorcal_jax.io.robot import RobotLog
from sensorcal_jax.localization.robot.ekf import (
    EKFState,
    ekf_init,
    ekf_localize,
    ekf_replace_mean,
    ekf_run,
    filter_arrays,
)
from sensorcal_jax.localization.robot.filters_reference import ekf_reference, rbpf_reference, resample_reference
from sensorcal_jax.localization.robot.rbpf import rbpf_draws, rbpf_localize, systematic_indices
from sensorcal_jax.models.robot import NoiseModel, increments_from_poses, prepare, rb_logdensity
from sensorcal_jax.sim import simulate_robot


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _log(kind="range_bearing", d=3, seed=0, noise=None, n_sensors=3, n_steps=6, extra=0.5):
    """Test-local simulator (d = 3 odometry and two sightings at some poses, which ``sim.robot`` does not
    make): sensors uniform in [2, 12] x [0, 10]; each step the robot goes to a point 0.5-1.2 m from a sensor
    (every sensor once first), turns by a random rotation2 (d = 3), and sights that sensor, plus with
    probability ``extra`` a second one (the next nearest)."""
    rng = np.random.default_rng(seed)
    noise = noise or NoiseModel.table7_1("moderate")
    pos = rng.uniform(0, 10, (n_sensors, 2)) + [2.0, 0.0]
    phi = rng.uniform(-np.pi, np.pi, n_sensors)
    order = list(rng.permutation(n_sensors))
    while len(order) < n_steps:
        c = int(rng.integers(n_sensors))
        if c != order[-1]:
            order.append(c)
    pose, poses, odo = np.zeros(3), [np.zeros(3)], []
    for t in range(n_steps):
        a = rng.uniform(-np.pi, np.pi)
        target = pos[order[t]] + rng.uniform(0.5, 1.2) * np.array([np.cos(a), np.sin(a)])
        dxy = target - pose[:2]
        true = np.array([_wrap(np.arctan2(dxy[1], dxy[0]) - pose[2]), np.hypot(*dxy), rng.normal(0, 0.3)])[:d]
        odo.append(true + rng.normal(0, noise.odometry_sd(true[None])[0]))
        th = pose[2] + true[0]
        pose = np.array([target[0], target[1], _wrap(th + (true[2] if d == 3 else 0.0))])
        poses.append(pose)
    step, sensor, z = [], [], []
    for t, p in enumerate(poses):
        dist = np.hypot(*(pos - p[:2]).T)
        seen = [int(np.argmin(dist))] if t == 0 else [order[t - 1]]
        if t > 0 and rng.random() < extra:
            seen.append(int(next(j for j in np.argsort(dist) if j != seen[0])))
        for j in seen:
            dx, dy = pos[j] - p[:2]
            c, s = np.cos(p[2]), np.sin(p[2])
            if kind == "range_bearing":
                zz = [
                    np.hypot(dx, dy) + rng.normal(0, noise.meas_pos_sd),
                    _wrap(np.arctan2(dy, dx) - p[2] + rng.normal(0, noise.meas_ang_sd)),
                ]
            else:
                zz = [
                    c * dx + s * dy + rng.normal(0, noise.meas_pos_sd),
                    -s * dx + c * dy + rng.normal(0, noise.meas_pos_sd),
                    _wrap(phi[j] - p[2] + rng.normal(0, noise.meas_ang_sd)),
                ]
            step.append(t)
            sensor.append(j)
            z.append(zz)
    return RobotLog(
        np.array(odo),
        np.array(step),
        np.array(sensor),
        np.array(z),
        kind,
        tuple(range(n_sensors)),
        truth_sensors=np.column_stack([pos, phi]) if kind == "relative_pose" else pos,
        truth_poses=np.array(poses),
        noise=noise,
    )


# rotations known (sd 1e-9 rad): relative-pose sightings and the translations are then linear-Gaussian
LINEAR = NoiseModel(rot_frac=0.0, rot_floor=1e-9, trans_frac=0.05, trans_floor=1e-3, meas_pos_sd=0.1, meas_ang_sd=0.025)


def _exact_linear_posterior(log, noise):
    """Brute-force Gaussian posterior of (final position, sensors) when the rotations are known: generalized
    least squares over the unknowns (translations t_1..t_T, sensors (x, y, phi)), flat priors, every
    reading a linear-Gaussian row.  Returns mean and covariance of (s_T xy, m_1 (x, y, phi), ...)."""
    u = np.asarray(log.odometry, float)
    T, n = u.shape[0], log.n_sensors
    sd = noise.odometry_sd(u)
    heading = np.zeros(T + 1)
    e = np.zeros((T, 2))  # direction of translation t
    for t in range(T):
        h = heading[t] + u[t, 0]
        e[t] = np.cos(h), np.sin(h)
        heading[t + 1] = h + (u[t, 2] if u.shape[1] == 3 else 0.0)
    S = [np.zeros((2, T))]
    for t in range(T):
        nxt = S[-1].copy()
        nxt[:, t] = e[t]
        S.append(nxt)
    N = T + 3 * n
    rows, rhs, var = [], [], []
    for t in range(T):
        r = np.zeros(N)
        r[t] = 1.0
        rows.append(r), rhs.append(u[t, 1]), var.append(sd[t, 1] ** 2)
    ref = {}
    for k in range(log.n_sightings):
        t, j, z = int(log.step[k]), int(log.sensor[k]), log.z[k]
        c, s = np.cos(heading[t]), np.sin(heading[t])
        Rt = np.array([[c, s], [-s, c]])
        blk = np.zeros((2, N))
        blk[:, :T] = -Rt @ S[t]
        blk[:, T + 3 * j : T + 3 * j + 2] = Rt
        for i in range(2):
            rows.append(blk[i]), rhs.append(z[i]), var.append(noise.meas_pos_sd**2)
        a = z[2] + heading[t]
        ref.setdefault(j, a)
        r = np.zeros(N)
        r[T + 3 * j + 2] = 1.0
        rows.append(r), rhs.append(ref[j] + _wrap(a - ref[j])), var.append(noise.meas_ang_sd**2)
    A, b, W = np.array(rows), np.array(rhs), 1.0 / np.array(var)
    cov = np.linalg.inv(A.T @ (W[:, None] * A))
    mean = cov @ A.T @ (W * b)
    L = np.zeros((2 + 3 * n, N))  # (s_T xy, sensors) as a linear map of the unknowns
    L[:2, :T] = S[T]
    L[2:, T:] = np.eye(3 * n)
    return L @ mean, L @ cov @ L.T


# ------------------------------------------------------------------------------------------------ EKF
@pytest.mark.parametrize("kind", ["range_bearing", "relative_pose"])
def test_ekf_matches_numpy_reference(kind):
    log = _log(kind, seed=1)
    assert np.bincount(log.step).max() == 2  # sequential sightings at one pose are exercised
    ref = ekf_reference(log, log.noise)
    with jax.enable_x64(True):
        r = ekf_localize(log)
    for name in ("pose_mean", "pose_cov", "sensor_mean", "sensor_cov", "sensor_mean_history"):
        np.testing.assert_allclose(getattr(r, name), ref[name], rtol=1e-9, atol=1e-11, err_msg=name)
    np.testing.assert_array_equal(r.seen_history, ref["seen_history"])
    np.testing.assert_allclose(np.asarray(r.state.mean), ref["mean"], rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(np.asarray(r.state.cov), ref["cov"], rtol=1e-9, atol=1e-11)
    assert not r.seen_history[0].all() and r.seen_history[-1].all()
    if kind == "range_bearing":  # float32 (the default): the same numbers to float32 rounding over 7 steps
        r32 = ekf_localize(log)
        np.testing.assert_allclose(r32.sensor_mean, ref["sensor_mean"], atol=1e-4)
        np.testing.assert_allclose(r32.sensor_cov, ref["sensor_cov"], rtol=1e-3, atol=1e-7)


TINY = NoiseModel(rot_frac=1e-6, trans_frac=1e-6, rot_floor=1e-7, trans_floor=1e-7, meas_pos_sd=1e-6, meas_ang_sd=1e-7)


@pytest.mark.parametrize("kind", ["range_bearing", "relative_pose"])
def test_ekf_with_tiny_noise_recovers_the_truth(kind):
    log = _log(kind, seed=1, noise=TINY)
    with jax.enable_x64(True):
        r = ekf_localize(log)
        moderate = ekf_localize(_log(kind, seed=1))
    truth = log.truth_sensors[:, :2]
    np.testing.assert_allclose(r.sensor_mean, truth, atol=1e-5)
    np.testing.assert_allclose(r.pose_mean[:, :2], log.truth_poses[:, :2], atol=1e-5)
    np.testing.assert_allclose(_wrap(r.pose_mean[:, 2] - log.truth_poses[:, 2]), 0.0, atol=1e-5)
    assert np.all(np.sqrt(np.trace(r.sensor_cov, axis1=1, axis2=2)) < 1e-4)
    if kind == "relative_pose":
        np.testing.assert_allclose(_wrap(r.sensor_orientation[0] - log.truth_sensors[:, 2]), 0.0, atol=1e-6)
    # far below what moderate noise gives on the same walk
    assert np.abs(moderate.sensor_mean - truth).max() > 1000 * np.abs(r.sensor_mean - truth).max()


@pytest.mark.slow  # the simulator's first call compiles its float64 readings: ~4 s
def test_ekf_on_the_shared_simulator_with_tiny_noise():
    """``sim.robot.simulate_robot`` (one sighting per pose, d = 2), float32: the truth to float32 rounding."""
    log = simulate_robot(4, 8, noise=TINY, kind="relative_pose", seed=3)
    r = ekf_localize(log)
    np.testing.assert_allclose(r.sensor_mean, log.truth_sensors, atol=2e-4)
    np.testing.assert_allclose(r.pose_mean[:, :2], log.truth_poses[:, :2], atol=2e-4)
    np.testing.assert_allclose(_wrap(r.pose_mean[:, 2] - log.truth_poses[:, 2]), 0.0, atol=1e-5)


def test_ekf_equals_the_exact_posterior_in_the_linear_gaussian_case():
    """Relative-pose sightings with known rotations: the model is linear-Gaussian in the translations and
    the sensors, so the EKF's joint mean and covariance of (final pose, every sensor) are the exact
    posterior's (brute-force generalized least squares over the whole log); only the 1e-9 rad rotation
    noise is linearized."""
    log = _log("relative_pose", seed=4, noise=LINEAR)
    mean, cov = _exact_linear_posterior(log, LINEAR)
    with jax.enable_x64(True):
        r = ekf_localize(log)
    n = log.n_sensors
    keep = np.r_[0, 1, 3 : 3 + 3 * n]  # drop the (known) heading
    m_ekf, c_ekf = np.asarray(r.state.mean)[keep], np.asarray(r.state.cov)[np.ix_(keep, keep)]
    ang = 2 + 3 * np.arange(n) + 2
    d = m_ekf - mean
    d[ang] = _wrap(d[ang])
    np.testing.assert_allclose(d, 0.0, atol=1e-8)
    np.testing.assert_allclose(c_ekf, cov, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(
        r.sensor_cov, np.array([cov[2 + 3 * j : 4 + 3 * j, 2 + 3 * j : 4 + 3 * j] for j in range(n)]), rtol=1e-6
    )
    assert np.abs(cov[:2, 2:]).max() > 1e-3  # the pose-sensor cross-covariances are far from zero


def test_ekf_run_restarts_and_replaced_means():
    log = _log("range_bearing", seed=1)
    with jax.enable_x64(True):
        arrays = filter_arrays(log)
        full, h_full = ekf_run(arrays, ekf_init(arrays), 0, arrays.n_steps + 1)
        mid, h1 = ekf_run(arrays, ekf_init(arrays), 0, 1)
        end, h2 = ekf_run(arrays, mid, 1, arrays.n_steps)
        np.testing.assert_allclose(np.asarray(end.cov), np.asarray(full.cov), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(
            np.concatenate([h1.sensor_mean, h2.sensor_mean]), h_full.sensor_mean, rtol=1e-12, atol=1e-14
        )
        # replace the mean after step 0 (as the MCMC correction does): only seen sensors take the new values
        new_pose, new_sensors = np.array([1.0, -2.0, 7.0]), np.arange(6.0).reshape(3, 2)
        rep = ekf_replace_mean(arrays, mid, pose=new_pose, sensors=new_sensors)
        seen = np.asarray(mid.seen)
        assert 0 < seen.sum() < 3
        block = np.asarray(rep.mean[3:]).reshape(3, 2)
        np.testing.assert_allclose(block[seen], new_sensors[seen])
        np.testing.assert_array_equal(block[~seen], 0.0)
        np.testing.assert_allclose(np.asarray(rep.mean[:3]), [1.0, -2.0, 7.0 - 2 * np.pi])
        np.testing.assert_array_equal(np.asarray(rep.cov), np.asarray(mid.cov))
        # the continuation from the replaced mean is the filter's own recursion from that state
        cont, _ = ekf_run(arrays, rep, 1, arrays.n_steps)
        by_hand = EKFState(jnp.asarray(rep.mean), mid.cov, mid.seen)
        again, _ = ekf_run(arrays, by_hand, 1, arrays.n_steps)
        np.testing.assert_array_equal(np.asarray(cont.mean), np.asarray(again.mean))
        assert np.abs(np.asarray(cont.mean) - np.asarray(end.mean)).max() > 0.1
        with pytest.raises(ValueError, match="start_step"):
            ekf_run(arrays, mid, 1, arrays.n_steps + 1)
        with pytest.raises(ValueError, match="sensors must have shape"):
            ekf_replace_mean(arrays, mid, sensors=np.zeros((2, 2)))


def test_ekf_samples_follow_its_joint_gaussian():
    log = _log("range_bearing", seed=1)
    r = ekf_localize(log)
    s = r.sample_sensors(0, 20000)
    assert s.shape == (20000, 3, 2)
    flat = s.reshape(len(s), -1)
    cov = r.sensor_joint_cov()
    sd = np.sqrt(np.diag(cov))
    # mean of 20000 draws: sd / sqrt(20000) = 0.007 sd; covariance entries: <= sqrt(2 / 20000) = 0.01 sd_i sd_j
    np.testing.assert_allclose((flat.mean(0) - r.sensor_mean.reshape(-1)) / sd, 0.0, atol=0.035)
    np.testing.assert_allclose(np.cov(flat.T) / np.outer(sd, sd), cov / np.outer(sd, sd), atol=0.05)


# ----------------------------------------------------------------------------------------------- RBPF
RBPF_CASES = [
    ("range_bearing", "motion", "systematic", 40, 1),
    ("relative_pose", "linearized", "multinomial", 200, 2),
    pytest.param("range_bearing", "linearized", "systematic", 40, 1, marks=pytest.mark.slow),
    pytest.param("range_bearing", "linearized", "systematic", 40, 3, marks=pytest.mark.slow),
]


@pytest.mark.parametrize("kind,proposal,resample,K,iters", RBPF_CASES)
def test_rbpf_matches_numpy_reference(kind, proposal, resample, K, iters):
    d = 3
    log = _log(kind, d=d, seed=2)
    with jax.enable_x64(True):
        r = rbpf_localize(
            log, K, proposal=proposal, seed=3, resample=resample, ess_threshold=0.7, linearize_iters=iters
        )
        eps, uni = rbpf_draws(3, K, log.n_steps, d, resample)
    ref = rbpf_reference(log, log.noise, K, proposal, eps, uni, resample, 0.7, iters)
    assert 0 < r.resampled.sum() < len(r.resampled)  # both branches of the resampling are exercised
    np.testing.assert_array_equal(r.resampled, ref["resampled"])
    tol = dict(rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(r.ess, ref["ess"], **tol)
    np.testing.assert_allclose(r.poses, ref["poses"], **tol)
    np.testing.assert_allclose(r.sensor_mean, ref["sensor_mean"][..., :2], **tol)
    np.testing.assert_allclose(r.sensor_cov, ref["sensor_cov"][..., :2, :2], **tol)
    np.testing.assert_allclose(r.log_weights, ref["log_weights"], **tol)
    np.testing.assert_allclose(r.log_path, ref["log_path"], **tol)
    np.testing.assert_allclose(r.log_evidence, ref["log_evidence"], **tol)
    np.testing.assert_allclose(r.mean_history, ref["mean_history"], **tol)
    if kind == "relative_pose":
        np.testing.assert_allclose(r.orientation_mean, ref["sensor_mean"][..., 2], **tol)
        np.testing.assert_allclose(r.orientation_var, ref["sensor_cov"][..., 2, 2], **tol)


def test_systematic_resampling():
    rng = np.random.default_rng(0)
    f = jax.jit(systematic_indices, static_argnums=2)
    for K in (7, 1000):
        for _ in range(3):
            w = rng.gamma(0.3, size=K)
            w /= w.sum()
            u = float(rng.uniform())
            idx = np.asarray(f(jnp.asarray(w, jnp.float32), u, K))
            counts = np.bincount(idx, minlength=K)
            # systematic resampling keeps each particle floor(K w) or ceil(K w) times (float32 slack)
            assert np.all(counts >= np.floor(K * w - 1e-3)) and np.all(counts <= np.ceil(K * w + 1e-3))
            assert np.all(np.diff(idx) >= 0)
            ref = resample_reference(w, u, "systematic")
            assert np.mean(idx == ref) > 0.99  # float32 cumsum vs float64 loop: rare boundary flips only


def test_ess_threshold_and_paths():
    """threshold 0 never resamples (the ESS is then that of the accumulated weights), threshold 1 resamples
    whenever the weights are uneven; the traced-back paths end at the particles and start at the origin."""
    log = _log("range_bearing", seed=2)
    K = 40
    with jax.enable_x64(True):
        never = rbpf_localize(log, K, seed=3, ess_threshold=0.0)
        always = rbpf_localize(log, K, seed=3, ess_threshold=1.0)
    assert not never.resampled.any()
    w = np.exp(never.log_weights)
    np.testing.assert_allclose(never.ess[-1], 1.0 / np.sum(w * w), rtol=1e-10)
    assert never.ess[-1] < 0.3 * K
    np.testing.assert_array_equal(always.resampled, always.ess < K)
    if always.resampled[-1]:
        np.testing.assert_allclose(always.log_weights, -math.log(K))
    np.testing.assert_allclose(always.ess[0], K)  # step 0 only initializes sensors: weights stay even
    for r in (never, always):
        p = r.paths()
        assert p.shape == (K, log.n_steps + 1, 3)
        np.testing.assert_array_equal(p[:, -1], r.poses)
        np.testing.assert_array_equal(p[:, 0], 0.0)
    np.testing.assert_array_equal(never.paths(), np.swapaxes(never.pose_history, 0, 1))


def test_rbpf_log_path_is_the_rao_blackwellized_density():
    """relative_pose: the particle's sensor Gaussians are exact given its path, so its log_path (odometry +
    predictive densities) differs from ``models.robot.rb_logdensity`` of its traced-back path by one
    constant shared by every particle: checks the ancestry, the accumulated densities, and the model."""
    log = _log("relative_pose", d=3, seed=2)
    with jax.enable_x64(True):
        r = rbpf_localize(log, 200, proposal="linearized", seed=3, resample="multinomial", ess_threshold=0.7)
        model = prepare(
            log.odometry, log.step, log.sensor, log.z, log.kind, log.n_sensors, log.noise, dtype=jnp.float64
        )
        density = jax.jit(lambda p: rb_logdensity(increments_from_poses(p, 3), model))
        lp = np.asarray(density(jnp.asarray(np.moveaxis(r.paths(), 0, -1))))
    diff = r.log_path - lp
    assert np.ptp(lp) > 5.0  # the particles differ
    np.testing.assert_allclose(diff - diff.mean(), 0.0, atol=1e-8)


# Monte Carlo error of the RBPF's mixture against the exact posterior (the linear case, float64), measured
# over 200 seeds (K = 200) and 40 seeds (K = 2000): one run's error in a sensor coordinate's mean has sd
# <= 0.018 m (linearized, K = 200) and <= 0.015 m (motion, K = 2000); the ratio of a mixture sd to the exact
# one has bias >= -0.015 and sd <= 0.08 (linearized, K = 200), bias >= -0.023 and sd <= 0.07 (motion,
# K = 2000).  The test averages S seeds (sd / sqrt(S)) and asserts |bias| + about 5 sd of the average.
@pytest.mark.parametrize(
    "proposal,resample,K,S,mean_tol,sd_rtol",
    [
        ("linearized", "multinomial", 200, 40, 0.015, 0.08),
        pytest.param("motion", "systematic", 2000, 10, 0.025, 0.14, marks=pytest.mark.slow),
    ],
)
def test_rbpf_mixture_matches_the_exact_posterior(proposal, resample, K, S, mean_tol, sd_rtol):
    log = _log("relative_pose", seed=4, noise=LINEAR)
    mean, cov = _exact_linear_posterior(log, LINEAR)
    n = log.n_sensors
    pos = (2 + 3 * np.arange(n)[:, None] + np.arange(2)).reshape(-1)
    ang = 2 + 3 * np.arange(n) + 2
    means, sds = [], []
    with jax.enable_x64(True):
        for seed in range(S):
            r = rbpf_localize(log, K, proposal=proposal, seed=seed, resample=resample)
            means.append(r.weighted_mean().reshape(-1))
            sds.append(np.sqrt(np.diagonal(r.weighted_cov(), axis1=1, axis2=2)).reshape(-1))
            # given the (known) headings the orientations do not depend on the path: exact in every particle
            np.testing.assert_allclose(_wrap(r.orientation_mean - mean[ang]), 0.0, atol=1e-7)
            np.testing.assert_allclose(r.orientation_var, np.broadcast_to(np.diag(cov)[ang], (K, n)), rtol=1e-6)
    exact_sd = np.sqrt(np.diag(cov)[pos])
    assert exact_sd.min() > 0.05  # wide enough for the tolerances to mean something
    np.testing.assert_allclose(np.mean(means, 0), mean[pos], atol=mean_tol)
    np.testing.assert_allclose(np.mean(sds, 0), exact_sd, rtol=sd_rtol)
    # the final-step draws (one map per resampled particle) follow the last run's mixture: 20000 draws,
    # mean error sd <= 0.14 / sqrt(20000) = 0.001 m, plus the systematic resampling's (smaller) noise
    s = r.sample_sensors(0, 20000)
    assert s.shape == (20000, n, 2)
    np.testing.assert_allclose(s.mean(0), r.weighted_mean(), atol=0.006)
    np.testing.assert_allclose(np.sqrt(s.var(0)), np.sqrt(np.diagonal(r.weighted_cov(), axis1=1, axis2=2)), rtol=0.05)


@pytest.mark.slow
def test_linearized_proposal_weights_are_unbiased():
    """One step, a close-range range-bearing sighting of a sensor seen from the start (the linearization is
    poor there): both proposals' log-evidence estimates are of the same p(z_1 | z_0, u), so they must agree.
    With 100000 particles the estimates' sd over seeds was 0.011 (motion) and 0.006 (linearized); 4 seeds
    each, the means agree within 0.03 (about 4.5 sd of the difference); also with a relinearized proposal."""
    noise = NoiseModel.table7_1("moderate")
    th, tr = 2.5, 9.0
    p1 = tr * np.array([np.cos(th), np.sin(th)])
    m = p1 + np.array([0.8, 0.5])
    z1 = [np.hypot(*(m - p1)), np.arctan2(*(m - p1)[::-1]) - th]
    log = RobotLog(
        np.array([[th, tr]]),
        np.array([0, 1]),
        np.array([0, 0]),
        np.array([[np.hypot(*m), np.arctan2(m[1], m[0])], z1]),
        "range_bearing",
        ("s",),
        noise=noise,
    )
    with jax.enable_x64(True):
        ev = {
            (p, i): np.mean(
                [
                    rbpf_localize(log, 100000, proposal=p, seed=s, ess_threshold=0.0, linearize_iters=i).log_evidence
                    for s in range(4)
                ]
            )
            for p, i in (("motion", 1), ("linearized", 1), ("linearized", 3))
        }
    assert abs(ev["motion", 1] - ev["linearized", 1]) < 0.03
    assert abs(ev["motion", 1] - ev["linearized", 3]) < 0.03


# ------------------------------------------------------------------------------------------ validation
def test_input_validation():
    log = _log("range_bearing", seed=1)
    bare = RobotLog(log.odometry, log.step, log.sensor, log.z, log.kind, log.sensor_ids)
    with pytest.raises(ValueError, match="noise must be a NoiseModel"):
        ekf_localize(log, noise={"meas_pos_sd": 0.1})
    with pytest.raises(ValueError, match="noise must be a NoiseModel"):
        rbpf_localize(log, 10, noise="moderate")
    with pytest.raises(ValueError, match="noise: the log carries no noise model"):
        ekf_localize(bare)
    with pytest.raises(ValueError, match="noise: the log carries no noise model"):
        rbpf_localize(bare, 10)
    with pytest.raises(ValueError, match="log must be a RobotLog"):
        ekf_localize({"odometry": log.odometry})
    for bad in (0, -3, 2.5, True, "100"):
        with pytest.raises(ValueError, match="n_particles must be a positive integer"):
            rbpf_localize(log, bad)
    with pytest.raises(ValueError, match="proposal must be one of"):
        rbpf_localize(log, 10, proposal="optimal")
    with pytest.raises(ValueError, match="resample must be one of"):
        rbpf_localize(log, 10, resample="residual")
    for bad in (-0.1, 1.5, float("nan"), None):
        with pytest.raises(ValueError, match="ess_threshold must be a number in"):
            rbpf_localize(log, 10, ess_threshold=bad)
    for bad in (0, 1.0, False):
        with pytest.raises(ValueError, match="linearize_iters must be a positive integer"):
            rbpf_localize(log, 10, proposal="linearized", linearize_iters=bad)
    with pytest.raises(ValueError, match="seed must be an integer"):
        rbpf_localize(log, 10, seed=True)
    arrays = filter_arrays(log)
    for start, steps in ((0, 0), (-1, 2), (5, 3), (0.5, 2)):
        with pytest.raises(ValueError, match="start_step|n_steps"):
            ekf_run(arrays, ekf_init(arrays), start, steps)
    with pytest.raises(ValueError, match="n must be a positive integer"):
        ekf_localize(log).sample_sensors(0, 0)
