"""localization.robot.gtsam_ml: GTSAM batch maximum likelihood on robot logs.

Noiseless logs are recovered exactly; on a noisy log GTSAM's optimum and landmark marginals agree with a
scipy.optimize.least_squares solve of the same factors written in NumPy (the reference); the real MRCLAM
data is a slow test."""

import jax
import numpy as np
import pytest
from scipy.optimize import least_squares

from sensorcal_jax.io.robot import RobotLog
from sensorcal_jax.localization.robot.gtsam_ml import dead_reckoning, first_sighting_sensors, odometry_pose2
from sensorcal_jax.localization.robot.metrics import aligned_rmse
from sensorcal_jax.models import robot as M

gtsam = pytest.importorskip("gtsam")
from mrclam_data import MRCLAM, needs_mrclam  # noqa: E402

from sensorcal_jax.localization.robot.gtsam_ml import build_graph, gtsam_batch_ml  # noqa: E402


# ---------------------------------------------------------------- NumPy Pose2 algebra (the reference)
def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _between(a, b):
    """a^-1 b for poses (x, y, theta)."""
    c, s = np.cos(a[2]), np.sin(a[2])
    d = b[:2] - a[:2]
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], _wrap(b[2] - a[2])])


def _logmap(p):
    w = p[2]
    if abs(w) < 1e-10:
        return p.copy()
    V = np.array([[np.sin(w) / w, -(1 - np.cos(w)) / w], [(1 - np.cos(w)) / w, np.sin(w) / w]])
    return np.r_[np.linalg.solve(V, p[:2]), w]


def _pose2(x, y, th):
    return np.array([x * np.cos(th) - y * np.sin(th), x * np.sin(th) + y * np.cos(th)])


# ---------------------------------------------------------------- logs
def _square_truth(d, laps=1, per_side=1):
    corners = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], float)
    pts = [np.zeros(2)]
    for _ in range(laps):
        for k in range(4):
            a, b = corners[k], corners[(k + 1) % 4]
            pts += [a + (b - a) * (j + 1) / per_side for j in range(per_side)]
    pts = np.array(pts)
    heading = np.r_[0.0, np.arctan2(*np.diff(pts, axis=0)[:, ::-1].T)]  # direction of travel into each pose
    if d == 3:
        heading = heading + 0.3 * np.sin(np.arange(len(pts)))  # the heading is free of the travel direction
    heading[0] = 0.0
    return np.column_stack([pts, heading])


_DEFAULT_NOISE = M.NoiseModel()


def _make_log(kind, d, rng=None, noise=_DEFAULT_NOISE, laps=1, per_side=1):
    """A square path, 3 (or 4) landmarks, every landmark seen from every other pose; noiseless when rng is None."""
    truth_poses = _square_truth(d, laps, per_side)
    with jax.enable_x64(True):
        inc = np.asarray(M.increments_from_poses(truth_poses, d))
        poses = np.asarray(M.poses_from_increments(inc))
        sensors = np.array([[1.0, 1.0, 0.4], [3.0, 1.5, -2.0], [-0.5, 1.2, 2.5], [1.2, 2.8, 1.0]])
        if kind == "range_bearing":
            sensors = sensors[:, :2]
        T = len(inc)
        step = np.repeat(np.arange(0, T + 1), 2)
        sensor = np.arange(len(step)) % len(sensors)
        width = 2 if kind == "range_bearing" else 3
        model = M.prepare(inc, step, sensor, np.ones((len(step), width)), kind, len(sensors), noise, dtype=np.float64)
        z = np.asarray(M.predict_measurement(poses, sensors, model))
    odo = inc.copy()
    if rng is not None:
        odo = inc + rng.normal(size=inc.shape) * noise.odometry_sd(inc)
        sd = (
            [noise.meas_pos_sd, noise.meas_ang_sd]
            if kind == "range_bearing"
            else [noise.meas_pos_sd, noise.meas_pos_sd, noise.meas_ang_sd]
        )
        z = z + rng.normal(size=z.shape) * sd
        z[:, -1] = _wrap(z[:, -1])
    log = RobotLog(
        odometry=odo,
        step=step,
        sensor=sensor,
        z=z,
        kind=kind,
        sensor_ids=tuple(range(len(sensors))),
        truth_sensors=sensors[:, :2],
        truth_poses=poses,
        noise=noise,
    )
    return log, poses, sensors


# ---------------------------------------------------------------- tests
def test_logmap_matches_gtsam():
    rng = np.random.default_rng(0)
    for _ in range(10):
        p = np.r_[rng.normal(size=2) * 3, rng.uniform(-3, 3)]
        assert np.allclose(_logmap(p), gtsam.Pose2.Logmap(gtsam.Pose2(*p)), atol=1e-12)


@pytest.mark.parametrize("d", [2, 3])
def test_odometry_covariance_is_the_linearized_model(d):
    """The factor's covariance is J Sigma J^T for J the derivative of GTSAM's error Logmap(z^-1 f(u + e))
    with respect to the increment noise e (central differences here)."""
    rng = np.random.default_rng(d)
    u = np.column_stack([rng.uniform(-1, 1, 6), rng.uniform(0.2, 2, 6)] + ([rng.uniform(-1, 1, 6)] if d == 3 else []))
    sd = M.NoiseModel().odometry_sd(u)
    rel, cov = odometry_pose2(u, sd)
    f = lambda v: np.array([v[1] * np.cos(v[0]), v[1] * np.sin(v[0]), v[0] + (v[2] if len(v) > 2 else 0.0)])
    h = 1e-6
    for t in range(len(u)):
        assert np.allclose(rel[t], f(u[t]))
        J = np.column_stack(
            [
                (_logmap(_between(rel[t], f(u[t] + h * e))) - _logmap(_between(rel[t], f(u[t] - h * e)))) / (2 * h)
                for e in np.eye(d)
            ]
        )
        expect = J @ np.diag(sd[t] ** 2) @ J.T
        if d == 2:
            expect[2, 2] += 1e-4**2  # the tiny sd tying the heading to rot1
        assert np.allclose(cov[t], expect, rtol=1e-6, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(cov[t]) > 0)
    # a zero-length step stays positive definite (sideways sd = sd_trans * sd_rot1)
    _, cov0 = odometry_pose2(np.zeros((1, d)), M.NoiseModel().odometry_sd(np.zeros((1, d))))
    assert np.linalg.eigvalsh(cov0[0]).min() > 0


@pytest.mark.parametrize("kind,d", [("range_bearing", 3), ("range_bearing", 2), ("relative_pose", 3)])
def test_noiseless_log_recovered(kind, d):
    log, poses, sensors = _make_log(kind, d)
    init = {"poses": dead_reckoning(log.odometry) + [0.05, -0.05, 0.02]}  # start away from the answer
    r = gtsam_batch_ml(log, initial=init)
    assert r.error < 1e-12 and r.initial_error > 1.0
    assert np.allclose(r.sensor_mean, sensors[:, :2], atol=1e-7)
    assert np.allclose(r.pose_mean[:, :2], poses[:, :2], atol=1e-7)
    assert np.allclose(_wrap(r.pose_mean[:, 2] - poses[:, 2]), 0.0, atol=1e-7)
    if kind == "relative_pose":
        assert np.allclose(_wrap(r.sensor_theta - sensors[:, 2]), 0.0, atol=1e-7)
    else:
        assert r.sensor_theta is None
    assert r.sensor_cov.shape == (len(sensors), 2, 2)
    assert np.all(np.linalg.eigvalsh(r.sensor_cov) > 0)


def _numpy_residuals(log, noise, prior_sd=1e-6, tiny_sd=1e-4):
    """The same factors in NumPy: whitened residuals of x = (poses (T+1, 3), sensors (n, 2)) flattened."""
    T, n = log.n_steps, log.n_sensors
    rel, cov = odometry_pose2(log.odometry, noise.odometry_sd(log.odometry), tiny_sd)
    Linv = np.linalg.inv(np.linalg.cholesky(cov))  # ||L^-1 e||^2 = e^T cov^-1 e
    z = np.asarray(log.z, float)

    def res(x):
        P = x[: 3 * (T + 1)].reshape(T + 1, 3)
        S = x[3 * (T + 1) :].reshape(n, 2)
        out = [_logmap(P[0]) / prior_sd]
        for t in range(T):
            out.append(Linv[t] @ _logmap(_between(rel[t], _between(P[t], P[t + 1]))))
        for k in range(log.n_sightings):
            p, m = P[log.step[k]], S[log.sensor[k]]
            dv = m - p[:2]
            b = _wrap(np.arctan2(dv[1], dv[0]) - p[2] - z[k, 1])
            out.append(np.array([b / noise.meas_ang_sd, (np.hypot(*dv) - z[k, 0]) / noise.meas_pos_sd]))
        return np.concatenate(out)

    return res


@pytest.mark.parametrize("d", [3, 2])
def test_noisy_log_matches_scipy_least_squares(d):
    noise = M.NoiseModel.table7_1("moderate")
    log, poses, sensors = _make_log("range_bearing", d, rng=np.random.default_rng(7 + d), noise=noise, per_side=2)
    res = _numpy_residuals(log, noise)
    P0 = dead_reckoning(log.odometry)
    x0 = np.r_[P0.ravel(), first_sighting_sensors(log, P0).ravel()]
    # the NumPy cost is GTSAM's cost (graph.error = 0.5 ||r||^2) at the initial values and at a perturbed point
    graph, values = build_graph(log, noise)
    assert graph.error(values) == pytest.approx(0.5 * np.sum(res(x0) ** 2), rel=1e-9)
    x1 = x0 + np.random.default_rng(1).normal(size=x0.shape) * 0.05
    T = log.n_steps
    v1 = gtsam.Values()
    from gtsam.symbol_shorthand import L, X

    for t in range(T + 1):
        v1.insert(X(t), gtsam.Pose2(*x1[3 * t : 3 * t + 3]))
    for i in range(log.n_sensors):
        v1.insert(L(i), x1[3 * (T + 1) + 2 * i : 3 * (T + 1) + 2 * i + 2].copy())
    assert graph.error(v1) == pytest.approx(0.5 * np.sum(res(x1) ** 2), rel=1e-9)

    r = gtsam_batch_ml(log)
    ref = least_squares(res, x0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    S_ref = ref.x[3 * (T + 1) :].reshape(-1, 2)
    P_ref = ref.x[: 3 * (T + 1)].reshape(-1, 3)
    assert r.error == pytest.approx(ref.cost, rel=1e-6)
    assert np.allclose(r.sensor_mean, S_ref, atol=1e-6)
    assert np.allclose(r.pose_mean[:, :2], P_ref[:, :2], atol=1e-6)
    assert np.allclose(_wrap(r.pose_mean[:, 2] - P_ref[:, 2]), 0.0, atol=1e-6)
    # Laplace covariance of the landmarks: (J^T J)^-1 at the optimum (the landmark block does not depend on
    # how the poses are parameterized)
    cov = np.linalg.inv(ref.jac.T @ ref.jac)[3 * (T + 1) :, 3 * (T + 1) :]
    blocks = np.stack([cov[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] for i in range(log.n_sensors)])
    assert np.allclose(r.sensor_cov, blocks, rtol=1e-4, atol=1e-10)
    # and the estimate is a sensible one: within a few sd of the truth
    assert np.max(np.abs(r.sensor_mean - sensors) / np.sqrt(np.diagonal(r.sensor_cov, axis1=1, axis2=2))) < 5


def test_bad_input():
    log, _, _ = _make_log("range_bearing", 3)
    bare = RobotLog(
        odometry=log.odometry, step=log.step, sensor=log.sensor, z=log.z, kind=log.kind, sensor_ids=log.sensor_ids
    )
    with pytest.raises(ValueError, match="noise"):
        gtsam_batch_ml(bare)
    with pytest.raises(ValueError, match=r"initial\['sensors'\]"):
        gtsam_batch_ml(log, initial={"sensors": np.zeros((2, 2))})
    with pytest.raises(ValueError, match="unknown keys"):
        gtsam_batch_ml(log, initial={"pose": None})


@pytest.mark.slow
@needs_mrclam
def test_mrclam_robot1_first_300_sightings():
    """Robot 1's first 300 landmark sightings: the data README reports an aligned landmark RMSE of about
    0.12 m for a GTSAM batch solve (ground truth with landmarks 11 and 17 swapped, as load_mrclam does)."""
    from sensorcal_jax.io.mrclam import load_mrclam  # our own module: an import error is a failure, not a skip

    log = load_mrclam(MRCLAM, robot=1, max_sightings=300)
    assert log.truth_frame == "other" and log.noise is not None
    r = gtsam_batch_ml(log)
    rmse = aligned_rmse(r.sensor_mean, log.truth_sensors[:, :2])
    print(
        f"MRCLAM robot 1, {log.n_sightings} sightings, {log.n_steps + 1} poses, {log.n_sensors} landmarks: "
        f"aligned RMSE {rmse:.3f} m, {r.iterations} LM iterations, {r.runtime_s:.2f} s"
    )
    assert rmse < 0.3
