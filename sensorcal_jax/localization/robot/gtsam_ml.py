"""Batch maximum-likelihood sensor map (and path) with GTSAM: the factor-graph baseline for Ch.7.

The log's model (:mod:`sensorcal_jax.models.robot`) as a factor graph:

* a ``Pose2`` ``X(t)`` per pose, ``PriorFactorPose2`` on ``X(0) = (0, 0, 0)`` with sd ``prior_sd``
  (the start pose defines the frame);
* per odometry step a ``BetweenFactorPose2(X(t-1), X(t))`` whose measurement is the increment as a
  relative pose, ``f(rot1, trans, rot2) = (trans cos rot1, trans sin rot1, rot1 + rot2)``.  The
  odometry model is Gaussian in ``(rot1, trans, rot2)`` with sd ``NoiseModel.odometry_sd`` of the
  measured motion; its covariance is carried to the factor's error space (GTSAM's Pose2 local
  coordinates at the measurement, ``Logmap(z^-1 h)``) to first order by ``B J``, ``J`` the Jacobian of
  ``f`` at the measured increment and ``B = diag(R(theta_z)^T, 1)`` (a world-frame displacement of the
  relative pose expressed in the measurement's own frame).  For two-component odometry (no
  ``rotation2``) the heading must equal ``rot1``: ``rot2`` enters with the small sd ``tiny_sd``.  At
  a zero-length step the linearization is singular across the heading (the sideways displacement is
  second order in the noise there), so ``J`` is taken with ``|trans|`` floored at its sd: the
  sideways sd is then ``sd_trans * sd_rot1``, the scale of that second-order term;
* per range-bearing sighting a ``BearingRangeFactor2D(X(step), L(sensor))`` with ``Rot2(bearing)``,
  range and sd ``(meas_ang_sd, meas_pos_sd)`` -- exactly the model's likelihood (bearing residual
  wrapped);  per relative-pose sighting a ``Pose2`` landmark and ``BetweenFactorPose2(X(step),
  L(sensor), Pose2(dx, dy, dtheta))`` with sd ``(pos, pos, ang)``: GTSAM's error is the Pose2 Logmap
  of the residual pose, equal to the model's ``(dx, dy, dtheta)`` residual to first order (the
  isotropic position noise makes the frame of the residual immaterial).

The optimum is the maximum of the joint likelihood (flat priors, Eq. 7.1) up to the linearization of
the odometry noise.  Each sensor's covariance is its ``gtsam.Marginals`` block (Laplace approximation
at the optimum); for Pose2 landmarks the position block is rotated to the world frame.

``pip install -e ".[bench]"`` installs GTSAM.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ...io.robot import RobotLog
from ...models.robot import NoiseModel

__all__ = ["GTSAMResult", "gtsam_batch_ml", "build_graph", "odometry_pose2", "dead_reckoning", "first_sighting_sensors"]


@dataclass(frozen=True)
class GTSAMResult:
    """sensor_mean (n, 2) and sensor_cov (n, 2, 2) in the start-pose frame; pose_mean (T + 1, 3);
    sensor_theta (n,) orientations for relative-pose logs (else None); error: final graph error
    (0.5 * sum of squared whitened residuals), initial_error at the initial values; iterations of
    Levenberg-Marquardt; runtime_s (graph build, optimization and marginals)."""

    sensor_mean: np.ndarray
    sensor_cov: np.ndarray
    pose_mean: np.ndarray
    error: float
    initial_error: float
    iterations: int
    runtime_s: float
    sensor_theta: np.ndarray | None = None


def _import_gtsam():
    try:
        import gtsam  # deferred: gtsam is optional (the [bench] extra)
    except ImportError as exc:  # pragma: no cover - exercised only without gtsam
        raise ImportError('the GTSAM baseline needs GTSAM: pip install -e ".[bench]"') from exc
    return gtsam


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def odometry_pose2(odometry, sd, tiny_sd: float = 1e-4):
    """Odometry (T, 2 | 3) and its sd (T, 2 | 3) -> relative poses (T, 3) ``(x, y, theta)`` and their
    covariances (T, 3, 3) in the Pose2 tangent space at each relative pose (see the module docstring)."""
    u, s = np.asarray(odometry, float), np.asarray(sd, float)
    if u.ndim != 2 or u.shape[1] not in (2, 3) or s.shape != u.shape:
        raise ValueError(f"odometry and sd must be (T, 2 | 3) of one shape, got {u.shape} and {s.shape}")
    rot1, trans = u[:, 0], u[:, 1]
    rot2 = u[:, 2] if u.shape[1] == 3 else np.zeros_like(rot1)
    sd3 = s if u.shape[1] == 3 else np.column_stack([s, np.full(len(u), tiny_sd)])
    c, sn = np.cos(rot1), np.sin(rot1)
    rel = np.stack([trans * c, trans * sn, rot1 + rot2], 1)
    tj = np.where(trans < 0, -1.0, 1.0) * np.maximum(np.abs(trans), s[:, 1])  # floored at its sd
    J = np.zeros((len(u), 3, 3))  # d(x, y, theta) / d(rot1, trans, rot2)
    J[:, 0, 0], J[:, 0, 1] = -tj * sn, c
    J[:, 1, 0], J[:, 1, 1] = tj * c, sn
    J[:, 2, 0], J[:, 2, 2] = 1.0, 1.0
    ct, st = np.cos(rel[:, 2]), np.sin(rel[:, 2])
    B = np.zeros((len(u), 3, 3))  # world displacement -> measurement frame
    B[:, 0, 0], B[:, 0, 1], B[:, 1, 0], B[:, 1, 1], B[:, 2, 2] = ct, st, -st, ct, 1.0
    A = B @ J
    cov = A @ (sd3[:, :, None] ** 2 * np.swapaxes(A, 1, 2))
    return rel, cov


def dead_reckoning(odometry) -> np.ndarray:
    """(T, 2 | 3) odometry -> (T + 1, 3) poses from (0, 0, 0) (NumPy twin of ``models.robot.poses_from_increments``)."""
    u = np.asarray(odometry, float)
    rot2 = u[:, 2] if u.shape[1] > 2 else np.zeros(len(u))
    after = np.cumsum(u[:, 0] + rot2)
    heading = after - rot2
    body = np.stack([np.cumsum(u[:, 1] * np.cos(heading)), np.cumsum(u[:, 1] * np.sin(heading)), after], 1)
    return np.vstack([np.zeros((1, 3)), body])


def first_sighting_sensors(log: RobotLog, poses) -> np.ndarray:
    """Each sensor placed by its first sighting from ``poses`` (T + 1, 3): (n, 2) or (n, 3) for relative pose."""
    poses = np.asarray(poses, float)
    first = np.array([int(np.flatnonzero(log.sensor == i)[0]) for i in range(log.n_sensors)])
    s = poses[log.step[first]]
    z = np.asarray(log.z, float)[first]
    if log.kind == "range_bearing":
        p = z[:, :1] * np.stack([np.cos(z[:, 1]), np.sin(z[:, 1])], 1)
    else:
        p = z[:, :2]
    c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
    xy = s[:, :2] + np.stack([c * p[:, 0] - sn * p[:, 1], sn * p[:, 0] + c * p[:, 1]], 1)
    if log.kind == "range_bearing":
        return xy
    return np.column_stack([xy, _wrap(s[:, 2] + z[:, 2])])


def _initial(log, initial):
    initial = {} if initial is None else dict(initial)
    unknown = set(initial) - {"poses", "sensors"}
    if unknown:
        raise ValueError(f"initial: unknown keys {sorted(unknown)} (expected 'poses' and/or 'sensors')")
    poses = initial.get("poses")
    poses = dead_reckoning(log.odometry) if poses is None else np.asarray(poses, float)
    if poses.shape != (log.n_steps + 1, 3) or not np.all(np.isfinite(poses)):
        raise ValueError(f"initial['poses'] must be finite with shape ({log.n_steps + 1}, 3), got {poses.shape}")
    sensors = initial.get("sensors")
    width = 2 if log.kind == "range_bearing" else 3
    sensors = first_sighting_sensors(log, poses) if sensors is None else np.asarray(sensors, float)
    if sensors.shape != (log.n_sensors, width) or not np.all(np.isfinite(sensors)):
        raise ValueError(
            f"initial['sensors'] must be finite with shape ({log.n_sensors}, {width}), got {sensors.shape}"
        )
    return poses, sensors


def build_graph(log: RobotLog, noise: NoiseModel, initial=None, prior_sd: float = 1e-6, tiny_sd: float = 1e-4):
    """(gtsam.NonlinearFactorGraph, gtsam.Values) of the log (see the module docstring)."""
    gtsam = _import_gtsam()
    from gtsam.symbol_shorthand import L, X  # deferred: gtsam is optional (the [bench] extra)

    graph = gtsam.NonlinearFactorGraph()
    graph.add(
        gtsam.PriorFactorPose2(X(0), gtsam.Pose2(0.0, 0.0, 0.0), gtsam.noiseModel.Isotropic.Sigma(3, float(prior_sd)))
    )
    rel, cov = odometry_pose2(log.odometry, noise.odometry_sd(log.odometry), tiny_sd)
    for t in range(log.n_steps):
        graph.add(
            gtsam.BetweenFactorPose2(X(t), X(t + 1), gtsam.Pose2(*rel[t]), gtsam.noiseModel.Gaussian.Covariance(cov[t]))
        )
    z = np.asarray(log.z, float)
    if log.kind == "range_bearing":
        nm = gtsam.noiseModel.Diagonal.Sigmas(np.array([noise.meas_ang_sd, noise.meas_pos_sd]))
        for k in range(log.n_sightings):
            graph.add(
                gtsam.BearingRangeFactor2D(X(int(log.step[k])), L(int(log.sensor[k])), gtsam.Rot2(z[k, 1]), z[k, 0], nm)
            )
    else:
        nm = gtsam.noiseModel.Diagonal.Sigmas(np.array([noise.meas_pos_sd, noise.meas_pos_sd, noise.meas_ang_sd]))
        for k in range(log.n_sightings):
            graph.add(gtsam.BetweenFactorPose2(X(int(log.step[k])), L(int(log.sensor[k])), gtsam.Pose2(*z[k]), nm))
    poses, sensors = _initial(log, initial)
    values = gtsam.Values()
    for t in range(log.n_steps + 1):
        values.insert(X(t), gtsam.Pose2(*poses[t]))
    for i in range(log.n_sensors):
        values.insert(L(i), sensors[i].copy() if log.kind == "range_bearing" else gtsam.Pose2(*sensors[i]))
    return graph, values


def gtsam_batch_ml(
    log: RobotLog,
    noise: NoiseModel | None = None,
    initial=None,
    max_iterations: int = 100,
    tol: float = 1e-10,
    prior_sd: float = 1e-6,
    tiny_sd: float = 1e-4,
) -> GTSAMResult:
    """Maximum-likelihood path and sensor map of ``log`` by Levenberg-Marquardt on its factor graph.

    noise: the noise model (default ``log.noise``; ValueError if neither is given).  initial: None
    (dead reckoning, each sensor from its first sighting) or a dict with ``poses`` (T + 1, 3) and/or
    ``sensors`` (n, 2 | 3).  tol: LM's relative and absolute error decrease tolerance.  prior_sd: sd of
    the prior fixing pose 0.  tiny_sd: sd tying a two-component step's heading to its rotation (1e-4 rad,
    a tenth of the default rotation floor; at 1e-6 ``gtsam.Marginals``' Cholesky already reports an
    indeterminate system on a small square log).
    """
    gtsam = _import_gtsam()
    from gtsam.symbol_shorthand import L, X  # deferred: gtsam is optional (the [bench] extra)

    if not isinstance(log, RobotLog):
        raise ValueError(f"log must be a RobotLog, got {type(log).__name__}")
    noise = log.noise if noise is None else noise
    if not isinstance(noise, NoiseModel):
        raise ValueError(
            "noise: pass a NoiseModel (the log carries none)"
            if noise is None
            else f"noise must be a NoiseModel, got {type(noise).__name__}"
        )
    t0 = time.perf_counter()
    graph, values = build_graph(log, noise, initial, prior_sd, tiny_sd)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(int(max_iterations))
    params.setRelativeErrorTol(float(tol))
    params.setAbsoluteErrorTol(float(tol))
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = opt.optimize()
    marginals = gtsam.Marginals(graph, result)
    poses = np.array([[p.x(), p.y(), p.theta()] for p in (result.atPose2(X(t)) for t in range(log.n_steps + 1))])
    n = log.n_sensors
    cov = np.empty((n, 2, 2))
    theta = None
    if log.kind == "range_bearing":
        mean = np.array([result.atPoint2(L(i)) for i in range(n)], float).reshape(n, 2)
        for i in range(n):
            cov[i] = marginals.marginalCovariance(L(i))
    else:
        lm = [result.atPose2(L(i)) for i in range(n)]
        mean = np.array([[p.x(), p.y()] for p in lm])
        theta = np.array([p.theta() for p in lm])
        for i in range(n):
            c, s = np.cos(theta[i]), np.sin(theta[i])
            R = np.array([[c, -s], [s, c]])  # tangent (landmark frame) -> world
            cov[i] = R @ marginals.marginalCovariance(L(i))[:2, :2] @ R.T
    return GTSAMResult(
        sensor_mean=mean,
        sensor_cov=cov,
        pose_mean=poses,
        error=float(graph.error(result)),
        initial_error=float(graph.error(values)),
        iterations=int(opt.iterations()),
        runtime_s=time.perf_counter() - t0,
        sensor_theta=theta,
    )
