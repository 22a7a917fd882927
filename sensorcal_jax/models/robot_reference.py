"""Plain NumPy reference of the Ch.7 robot model (:mod:`sensorcal_jax.models.robot`), for the tests.

Written from the conventions in that module's docstring, not from its code: loops over steps,
sightings and sensors, float64, and the Rao-Blackwellized marginal in the *canonical (information)
form* of a product of Gaussians,

    log int prod_k N(m; mu_k, S_k) dm
        = sum_k [-1/2 log det(2 pi S_k) - 1/2 mu_k' A_k mu_k] + 1/2 eta' L^-1 eta + 1/2 log det(2 pi L^-1),

with ``A_k = S_k^-1``, ``L = sum_k A_k``, ``eta = sum_k A_k mu_k`` (the library takes residuals about the
conditional mean instead).  Range-bearing sightings are densities of ``(r, b)``: the Cartesian Gaussian
times the polar Jacobian ``r``.  A relative-pose sensor's orientation is the 1-D version of the same
product, each reading ``a_k = theta_k + dtheta_k`` unwrapped about the sensor's *first* reading (the
library uses the circular mean; the two agree whenever a sensor's readings span less than pi).

The odometry term covers the white model, the correlated bias (dense covariance) and the slip mixture
(the two Gaussian densities summed, not a log-sum-exp).

``log`` arguments are anything with ``odometry, step, sensor, z, kind, n_sensors`` (an
``io.robot.RobotLog``, or :class:`RefData`); ``noise`` is a ``models.robot.NoiseModel``.  Every
function takes trailing chain axes (``(T, d, *chains)`` increments, ``(T + 1, 3, *chains)`` poses,
``(n, 2 | 3, *chains)`` sensors) and loops over them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = [
    "RefData",
    "wrap",
    "poses_from_increments",
    "increments_from_poses",
    "odometry_sd",
    "odometry_logdensity",
    "predict_measurement",
    "measurement_logdensity",
    "joint_logdensity",
    "sighting_gaussian",
    "sensor_conditional",
    "rb_logmarginal",
    "rb_logdensity",
]

_LOG2PI = math.log(2.0 * math.pi)


class RefData(NamedTuple):
    odometry: np.ndarray  # (T, d)
    step: np.ndarray  # (K,)
    sensor: np.ndarray  # (K,)
    z: np.ndarray  # (K, 2 | 3)
    kind: str
    n_sensors: int


def wrap(a):
    """Angle to [-pi, pi)."""
    return (np.asarray(a, float) + np.pi) % (2.0 * np.pi) - np.pi


def _chains(x, lead: int):
    x = np.asarray(x, float)
    return x.shape[lead:]


def _at(x, lead: int, idx):
    return np.asarray(x, float)[(slice(None),) * lead + idx]


# --- path --------------------------------------------------------------------------------------------


def poses_from_increments(inc):
    """(T, d, *c) (rotation, translation[, rotation2]) -> (T + 1, 3, *c), from (0, 0, 0); headings not wrapped."""
    inc = np.asarray(inc, float)
    T, d = inc.shape[:2]
    out = np.zeros((T + 1, 3) + inc.shape[2:])
    x = np.zeros(inc.shape[2:])
    y = np.zeros(inc.shape[2:])
    th = np.zeros(inc.shape[2:])
    for t in range(T):
        th = th + inc[t, 0]
        x = x + inc[t, 1] * np.cos(th)
        y = y + inc[t, 1] * np.sin(th)
        if d == 3:
            th = th + inc[t, 2]
        out[t + 1, 0], out[t + 1, 1], out[t + 1, 2] = x, y, th
    return out


def increments_from_poses(poses, d: int):
    """(T + 1, 3, *c) -> (T, d, *c).  d = 3: rotate towards the next position, translate, rotate to its heading;
    d = 2: the rotation from the previous direction of travel (pose 0's heading for the first step)."""
    poses = np.asarray(poses, float)
    T = poses.shape[0] - 1
    out = np.zeros((T, d) + poses.shape[2:])
    prev_dir = poses[0, 2]
    for t in range(T):
        dx = poses[t + 1, 0] - poses[t, 0]
        dy = poses[t + 1, 1] - poses[t, 1]
        direction = np.arctan2(dy, dx)
        trans = np.hypot(dx, dy)
        if d == 3:
            out[t, 0] = wrap(direction - poses[t, 2])
            out[t, 1] = trans
            out[t, 2] = wrap(poses[t + 1, 2] - direction)
        else:
            out[t, 0] = wrap(direction - prev_dir)
            out[t, 1] = trans
        prev_dir = direction
    return out


def odometry_sd(odometry, noise):
    """(T, d) measured odometry -> sd per component: frac * |u| + floor (rotation, translation, rotation2)."""
    u = np.asarray(odometry, float)
    sd = np.zeros_like(u)
    for t in range(u.shape[0]):
        for j in range(u.shape[1]):
            if j == 1:
                sd[t, j] = noise.trans_frac * abs(u[t, j]) + noise.trans_floor
            else:
                sd[t, j] = noise.rot_frac * abs(u[t, j]) + noise.rot_floor
    return sd


def _normal_logpdf(r, sd):
    return -0.5 * (r / sd) ** 2 - math.log(sd) - 0.5 * _LOG2PI


def odometry_logdensity(inc, odometry, noise):
    """sum over steps and components of log N(u; inc, sd^2), rotation residuals wrapped; (*c,)."""
    inc = np.asarray(inc, float)
    u = np.asarray(odometry, float)
    sd = odometry_sd(u, noise)
    if getattr(noise, "odo_bias_sd", 0.0) > 0.0:
        return _correlated_odometry_logdensity(inc, u, sd, noise.odo_bias_sd, noise.odo_bias_corr)
    p = getattr(noise, "odo_slip_p", 0.0)
    out = np.zeros(inc.shape[2:])
    for t in range(u.shape[0]):
        for j in range(u.shape[1]):
            r = inc[t, j] - u[t, j]
            if j != 1:
                r = wrap(r)
            if p > 0.0:  # slip events: (1 - p) N(0, sd^2) + p N(0, (k sd)^2), the densities summed
                k = noise.odo_slip_k
                out = out + np.log(
                    (1 - p) * np.exp(_normal_logpdf(r, sd[t, j])) + p * np.exp(_normal_logpdf(r, k * sd[t, j]))
                )
            else:
                out = out + _normal_logpdf(r, sd[t, j])
    return out


def _correlated_odometry_logdensity(inc, u, sd, sigma, rho):
    """Each component's standardized residuals r ~ N(0, I + sigma^2 rho^|i-k|) (``models.odometry_bias``),
    by the dense covariance: log N(r; 0, C) - sum log sd."""
    T, d = u.shape
    lag = np.abs(np.subtract.outer(np.arange(T), np.arange(T)))
    C = np.eye(T) + sigma * sigma * rho**lag
    sign, logdet = np.linalg.slogdet(C)
    Ci = np.linalg.inv(C)
    out = np.zeros(inc.shape[2:])
    for c in np.ndindex(*inc.shape[2:]):
        total = 0.0
        for j in range(d):
            r = np.array([(wrap(inc[t, j][c] - u[t, j]) if j != 1 else inc[t, j][c] - u[t, j]) for t in range(T)])
            r = r / sd[:, j]
            total += -0.5 * (r @ Ci @ r) - 0.5 * logdet - 0.5 * T * math.log(2 * math.pi) - np.sum(np.log(sd[:, j]))
        out[c] = total
    return out


# --- sightings ---------------------------------------------------------------------------------------


def _predict_one(pose, m, kind):
    dx, dy = m[0] - pose[0], m[1] - pose[1]
    th = pose[2]
    if kind == "range_bearing":
        return np.array([math.hypot(dx, dy), float(wrap(math.atan2(dy, dx) - th))])
    c, s = math.cos(th), math.sin(th)
    return np.array([c * dx + s * dy, -s * dx + c * dy, float(wrap(m[2] - th))])


def predict_measurement(poses, sensors, step, sensor, kind):
    """(T + 1, 3, *c) poses, (n, 2 | 3, *c) sensors -> (K, 2 | 3, *c) noise-free readings."""
    chains = _chains(poses, 2)
    width = 2 if kind == "range_bearing" else 3
    out = np.zeros((len(step), width) + chains)
    for idx in np.ndindex(*chains):
        P, S = _at(poses, 2, idx), _at(sensors, 2, idx)
        for k in range(len(step)):
            out[(k, slice(None)) + idx] = _predict_one(P[step[k]], S[sensor[k]], kind)
    return out


def measurement_logdensity(poses, sensors, log, noise):
    """Exact sighting log likelihood, (*c,)."""
    chains = _chains(poses, 2)
    pred = predict_measurement(poses, sensors, log.step, log.sensor, log.kind)
    z = np.asarray(log.z, float)
    out = np.zeros(chains)
    for idx in np.ndindex(*chains):
        tot = 0.0
        for k in range(len(z)):
            p = pred[(k, slice(None)) + idx]
            if log.kind == "range_bearing":
                tot += _normal_logpdf(z[k, 0] - p[0], noise.meas_pos_sd)
                tot += _normal_logpdf(float(wrap(z[k, 1] - p[1])), noise.meas_ang_sd)
            else:
                tot += _normal_logpdf(z[k, 0] - p[0], noise.meas_pos_sd)
                tot += _normal_logpdf(z[k, 1] - p[1], noise.meas_pos_sd)
                tot += _normal_logpdf(float(wrap(z[k, 2] - p[2])), noise.meas_ang_sd)
        out[idx] = tot
    return out


def joint_logdensity(inc, sensors, log, noise):
    """Eq. 7.1 up to a constant: odometry + exact sightings, (*c,)."""
    return odometry_logdensity(inc, log.odometry, noise) + measurement_logdensity(
        poses_from_increments(inc), sensors, log, noise
    )


def sighting_gaussian(pose, z_k, kind, noise):
    """One sighting as a world-frame Gaussian for the sensor position: mu (2,), cov (2, 2)."""
    if kind == "relative_pose":
        p = np.array([z_k[0], z_k[1]])
        C = np.eye(2) * noise.meas_pos_sd**2
    else:
        r, b = z_k[0], z_k[1]
        p = np.array([r * math.cos(b), r * math.sin(b)])
        J = np.array([[math.cos(b), -r * math.sin(b)], [math.sin(b), r * math.cos(b)]])
        C = J @ np.diag([noise.meas_pos_sd**2, noise.meas_ang_sd**2]) @ J.T
    c, s = math.cos(pose[2]), math.sin(pose[2])
    R = np.array([[c, -s], [s, c]])
    return np.array([pose[0], pose[1]]) + R @ p, R @ C @ R.T


def _unwrapped_angles(P, log, i):
    """Relative pose: sensor i's readings a_k = theta_k + dtheta_k, unwrapped about its first reading."""
    rows = [k for k in range(len(log.step)) if log.sensor[k] == i]
    a = [P[log.step[k], 2] + log.z[k, 2] for k in rows]
    return np.array([a[0] + float(wrap(ak - a[0])) for ak in a])


def _information(P, log, noise, i):
    """Sensor i's information matrix L and vector eta summed over its sightings' Gaussians, and the per-sighting
    terms (k, mu, S, S^-1)."""
    L, eta, terms = np.zeros((2, 2)), np.zeros(2), []
    for k in range(len(log.step)):
        if log.sensor[k] != i:
            continue
        mu, S = sighting_gaussian(P[log.step[k]], np.asarray(log.z[k], float), log.kind, noise)
        A = np.linalg.inv(S)
        L += A
        eta += A @ mu
        terms.append((k, mu, S, A))
    return L, eta, terms


def _conditional_one(P, log, noise):
    n = log.n_sensors
    mean, cov = np.zeros((n, 2)), np.zeros((n, 2, 2))
    phi, phi_sd = np.zeros(n), np.zeros(n)
    for i in range(n):
        L, eta, _ = _information(P, log, noise, i)
        cov[i] = np.linalg.inv(L)
        mean[i] = cov[i] @ eta
        if log.kind == "relative_pose":
            a = _unwrapped_angles(P, log, i)
            phi[i] = float(wrap(a.mean()))
            phi_sd[i] = noise.meas_ang_sd / math.sqrt(len(a))
    return mean, cov, phi, phi_sd


def sensor_conditional(poses, log, noise):
    """Given the path, each sensor's Gaussian: mean (n, 2, *c), cov (n, 2, 2, *c); relative pose also the
    orientation's mean (n, *c) and sd (n,)."""
    chains = _chains(poses, 2)
    n = log.n_sensors
    mean, cov = np.zeros((n, 2) + chains), np.zeros((n, 2, 2) + chains)
    phi, phi_sd = np.zeros((n,) + chains), np.zeros(n)
    for idx in np.ndindex(*chains):
        m, c, p, ps = _conditional_one(_at(poses, 2, idx), log, noise)
        mean[(Ellipsis,) + idx], cov[(Ellipsis,) + idx], phi[(Ellipsis,) + idx], phi_sd = m, c, p, ps
    if log.kind == "relative_pose":
        return mean, cov, phi, phi_sd
    return mean, cov


def _rb_one(P, log, noise):
    total = 0.0
    for i in range(log.n_sensors):
        L, eta, terms = _information(P, log, noise, i)
        acc = 0.0
        for k, mu, S, A in terms:
            acc += -0.5 * np.linalg.slogdet(2 * np.pi * S)[1] - 0.5 * mu @ A @ mu
            if log.kind == "range_bearing":
                acc += math.log(log.z[k, 0])  # density of (r, b): the polar Jacobian
        Linv = np.linalg.inv(L)
        total += acc + 0.5 * eta @ Linv @ eta + 0.5 * np.linalg.slogdet(2 * np.pi * Linv)[1]
        if log.kind == "relative_pose":
            a = _unwrapped_angles(P, log, i)
            s2 = noise.meas_ang_sd**2
            lam, e = len(a) / s2, a.sum() / s2
            total += (
                np.sum(-0.5 * np.log(2 * np.pi * s2) - 0.5 * a * a / s2)
                + 0.5 * e * e / lam
                + 0.5 * math.log(2 * np.pi / lam)
            )
    return total


def rb_logmarginal(poses, log, noise):
    """log of the integral over every sensor of the product of its sightings' Gaussians, (*c,)."""
    chains = _chains(poses, 2)
    out = np.zeros(chains)
    for idx in np.ndindex(*chains):
        out[idx] = _rb_one(_at(poses, 2, idx), log, noise)
    return out


def rb_logdensity(inc, log, noise):
    """Eq. 7.4 up to a constant: odometry + Rao-Blackwellized sensors, (*c,)."""
    return odometry_logdensity(inc, log.odometry, noise) + rb_logmarginal(poses_from_increments(inc), log, noise)
