"""Plain NumPy references (loops, float64) for the EKF (:mod:`.ekf`) and the RBPF (:mod:`.rbpf`).

Written independently of the JAX kernels: the EKF here grows its state as sensors are first seen
(textbook augmentation, sensors in order of first sighting) instead of a fixed-size state with a mask,
and the RBPF loops over particles and keeps each particle's map as a dict.  Same model and the same
formulas (Joseph-form updates, wrapped angle innovations); the RBPF takes the random numbers from
``rbpf.rbpf_draws``.
"""

from __future__ import annotations

import math

import numpy as np

from ...io.robot import RobotLog
from ...models.robot import NoiseModel

__all__ = ["ekf_reference", "rbpf_reference", "resample_reference"]

_EPS_R2 = 1e-12


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _motion(pose, inc):
    a, tr = inc[0], inc[1]
    b = inc[2] if len(inc) == 3 else 0.0
    th = pose[2] + a
    new = np.array([pose[0] + tr * math.cos(th), pose[1] + tr * math.sin(th), _wrap(th + b)])
    F = np.array([[1, 0, -tr * math.sin(th)], [0, 1, tr * math.cos(th)], [0, 0, 1.0]])
    G = np.array([[-tr * math.sin(th), math.cos(th), 0], [tr * math.cos(th), math.sin(th), 0], [1.0, 0, 1]])
    return new, F, G[:, : len(inc)]


def _measure(kind, pose, m):
    """Predicted reading, d/d pose, d/d sensor state."""
    dx, dy, th = m[0] - pose[0], m[1] - pose[1], pose[2]
    if kind == "range_bearing":
        q = dx * dx + dy * dy + _EPS_R2
        r = math.sqrt(q)
        zhat = np.array([math.sqrt(dx * dx + dy * dy), _wrap(math.atan2(dy, dx) - th)])
        return (
            zhat,
            np.array([[-dx / r, -dy / r, 0], [dy / q, -dx / q, -1]]),
            np.array([[dx / r, dy / r], [-dy / q, dx / q]]),
        )
    c, s = math.cos(th), math.sin(th)
    Rt = np.array([[c, s], [-s, c]])
    loc = Rt @ np.array([dx, dy])
    Hs = np.zeros((3, 3))
    Hs[:2, :2] = -Rt
    Hs[:2, 2] = [loc[1], -loc[0]]
    Hs[2, 2] = -1
    Hm = np.zeros((3, 3))
    Hm[:2, :2] = Rt
    Hm[2, 2] = 1
    return np.array([loc[0], loc[1], _wrap(m[2] - th)]), Hs, Hm


def _invert(kind, pose, z):
    """Sensor state from a reading, d/d pose, d/d reading."""
    th = pose[2]
    if kind == "range_bearing":
        r, a = z[0], th + z[1]
        m = pose[:2] + r * np.array([math.cos(a), math.sin(a)])
        Js = np.array([[1, 0, -r * math.sin(a)], [0, 1, r * math.cos(a)]])
        Jz = np.array([[math.cos(a), -r * math.sin(a)], [math.sin(a), r * math.cos(a)]])
        return m, Js, Jz
    c, s = math.cos(th), math.sin(th)
    Rm = np.array([[c, -s], [s, c]])
    w = Rm @ z[:2]
    m = np.array([pose[0] + w[0], pose[1] + w[1], _wrap(th + z[2])])
    Js = np.eye(3)
    Js[:2, 2] = [-w[1], w[0]]
    Jz = np.eye(3)
    Jz[:2, :2] = Rm
    return m, Js, Jz


def _angle(kind):
    return 1 if kind == "range_bearing" else 2


def _meas_cov(kind, noise):
    p, a = noise.meas_pos_sd**2, noise.meas_ang_sd**2
    return np.diag([p, a] if kind == "range_bearing" else [p, p, a])


def _logpdf(nu, S):
    return float(-0.5 * nu @ np.linalg.solve(S, nu) - 0.5 * np.linalg.slogdet(2 * np.pi * S)[1])


def ekf_reference(log: RobotLog, noise: NoiseModel) -> dict:
    """EKF-SLAM with a growing state; returns pose_mean (T+1, 3), pose_cov (T+1, 3, 3), sensor_mean (n, 2),
    sensor_cov (n, 2, 2), sensor_mean_history (T+1, n, 2), seen_history (T+1, n), and the final joint
    state in the fixed layout of :mod:`.ekf` (mean, cov)."""
    kind, n = log.kind, log.n_sensors
    q = 3 if kind == "relative_pose" else 2
    R = _meas_cov(kind, noise)
    u = np.asarray(log.odometry, float)
    sd = noise.odometry_sd(u)
    T = u.shape[0]
    x, P, order = np.zeros(3), np.zeros((3, 3)), []
    out = {k: [] for k in ("pose_mean", "pose_cov", "sensor_mean_history", "seen_history")}
    for t in range(T + 1):
        if t > 0:
            x[:3], F, G = _motion(x[:3], u[t - 1])
            Fx = np.eye(len(x))
            Fx[:3, :3] = F
            P = Fx @ P @ Fx.T
            P[:3, :3] += G @ np.diag(sd[t - 1] ** 2) @ G.T
        for k in np.flatnonzero(log.step == t):
            j, z = int(log.sensor[k]), np.asarray(log.z[k], float)
            if j not in order:
                m, Js, Jz = _invert(kind, x[:3], z)
                J = np.zeros((q, len(x)))
                J[:, :3] = Js
                P = np.block([[P, P @ J.T], [J @ P, J @ P @ J.T + Jz @ R @ Jz.T]])
                x = np.concatenate([x, m])
                order.append(j)
                continue
            o = 3 + q * order.index(j)
            zhat, Hs, Hm = _measure(kind, x[:3], x[o : o + q])
            H = np.zeros((len(zhat), len(x)))
            H[:, :3], H[:, o : o + q] = Hs, Hm
            nu = z - zhat
            nu[_angle(kind)] = _wrap(nu[_angle(kind)])
            Kg = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
            x = x + Kg @ nu
            x[2] = _wrap(x[2])
            if q == 3:
                x[o + 2] = _wrap(x[o + 2])
            IKH = np.eye(len(x)) - Kg @ H
            P = IKH @ P @ IKH.T + Kg @ R @ Kg.T
            P = 0.5 * (P + P.T)
        hist, seen = np.zeros((n, 2)), np.zeros(n, bool)
        for i, j in enumerate(order):
            hist[j], seen[j] = x[3 + q * i : 5 + q * i], True
        out["pose_mean"].append(x[:3].copy())
        out["pose_cov"].append(P[:3, :3].copy())
        out["sensor_mean_history"].append(hist)
        out["seen_history"].append(seen)
    perm = np.concatenate([np.arange(3)] + [3 + q * order.index(j) + np.arange(q) for j in range(n)])
    out = {k: np.array(v) for k, v in out.items()}
    out["mean"], out["cov"] = x[perm], P[np.ix_(perm, perm)]
    out["sensor_mean"] = out["sensor_mean_history"][-1]
    out["sensor_cov"] = np.array([out["cov"][3 + q * j : 5 + q * j, 3 + q * j : 5 + q * j] for j in range(n)])
    return out


def resample_reference(w, uni, resample: str = "systematic"):
    """Ancestor indices by the two-pointer loop: systematic (one uniform) or multinomial (K uniforms)."""
    K = len(w)
    c = np.cumsum(w)
    pos = (np.arange(K) + uni) / K * c[-1] if resample == "systematic" else np.asarray(uni) * c[-1]
    idx = np.empty(K, int)
    for i, p in enumerate(pos):
        j = 0
        while j < K - 1 and c[j] <= p:
            j += 1
        idx[i] = j
    return idx


def _linearized_proposal(log, rows, seen, mapk, pose, u_t, sd_t, R, linearize_iters):
    """(mean, covariance) of the linearized proposal over the step's standardized increment noise, given the
    particle's map ``mapk`` of the sensors ``seen`` before the step: ``linearize_iters`` Gauss-Newton passes,
    linearized at u + sd * mean (the odometry's pose first)."""
    kind, d = log.kind, u_t.shape[0]
    mv = np.zeros(d)
    for _ in range(linearize_iters):
        s_lin, _, G = _motion(pose, u_t + sd_t * mv)
        Gv = G * sd_t
        A, b = np.zeros((d, d)), np.zeros(d)
        for r in rows:
            j = int(log.sensor[r])
            if j not in seen:
                continue
            mu, S = mapk[j]
            zhat, Hs, Hm = _measure(kind, s_lin, mu)
            Zi = np.linalg.inv(Hm @ S @ Hm.T + R)
            nu = np.asarray(log.z[r], float) - zhat
            nu[_angle(kind)] = _wrap(nu[_angle(kind)])
            Hv = Hs @ Gv
            A += Hv.T @ Zi @ Hv
            b += Hv.T @ Zi @ (nu + Hv @ mv)
        Sv = np.linalg.inv(np.eye(d) + A)
        mv = Sv @ b
    return mv, Sv


def _sighting_update(kind, q, mapk, j, pose, z, R) -> float:
    """EKF update (Joseph form) of sensor ``j``'s Gaussian in the particle's map by the reading ``z`` from
    ``pose``; returns the reading's log likelihood."""
    mu, S = mapk[j]
    zhat, _, Hm = _measure(kind, pose, mu)
    nu = z - zhat
    nu[_angle(kind)] = _wrap(nu[_angle(kind)])
    Z = Hm @ S @ Hm.T + R
    Kg = S @ Hm.T @ np.linalg.inv(Z)
    mu = mu + Kg @ nu
    if q == 3:
        mu[2] = _wrap(mu[2])
    IKH = np.eye(q) - Kg @ Hm
    S = IKH @ S @ IKH.T + Kg @ R @ Kg.T
    mapk[j] = (mu, 0.5 * (S + S.T))
    return _logpdf(nu, Z)


def _weighted_mean(maps, w, n) -> np.ndarray:
    """(n, 2) the particles' sensor positions averaged with weights ``w`` (a sensor not yet seen: 0)."""
    mean = np.zeros((n, 2))
    for k in range(len(maps)):
        for j, (mu, _) in maps[k].items():
            mean[j] += w[k] * mu[:2]
    return mean


def rbpf_reference(
    log: RobotLog,
    noise: NoiseModel,
    n_particles: int,
    proposal: str,
    eps,
    uni,
    resample: str = "systematic",
    ess_threshold: float = 0.5,
    linearize_iters: int = 1,
) -> dict:
    """FastSLAM with loops over steps, particles and sightings; ``eps`` (T+1, K, d), ``uni`` (T+1,) or
    (T+1, K) the random numbers of ``rbpf.rbpf_draws``.  Returns poses, sensor_mean (K, n, q),
    sensor_cov (K, n, q, q), log_weights, ess, resampled, mean_history, log_path, log_evidence."""
    kind, n, K = log.kind, log.n_sensors, n_particles
    q = 3 if kind == "relative_pose" else 2
    R = _meas_cov(kind, noise)
    u = np.asarray(log.odometry, float)
    sd = noise.odometry_sd(u)
    d = u.shape[1]
    poses = np.zeros((K, 3))
    maps = [dict() for _ in range(K)]
    logw, log_path, log_ev = np.full(K, -math.log(K)), np.zeros(K), 0.0
    seen = set()
    ess_h, res_h, mean_h = [], [], []
    for t in range(u.shape[0] + 1):
        rows = np.flatnonzero(log.step == t)
        incr = np.zeros(K)
        for k in range(K):
            if t > 0:
                v, lr = eps[t, k].astype(float), 0.0
                if proposal == "linearized":
                    mv, Sv = _linearized_proposal(
                        log, rows, seen, maps[k], poses[k], u[t - 1], sd[t - 1], R, linearize_iters
                    )
                    v = mv + np.linalg.cholesky(Sv) @ v
                    lr = _logpdf(v, np.eye(d)) - _logpdf(v - mv, Sv)
                poses[k] = _motion(poses[k], u[t - 1] + sd[t - 1] * v)[0]
                log_path[k] += -0.5 * v @ v
                incr[k] = lr
            for r in rows:
                j, z = int(log.sensor[r]), np.asarray(log.z[r], float)
                if j not in maps[k]:
                    m, _, Jz = _invert(kind, poses[k], z)
                    maps[k][j] = (m, Jz @ R @ Jz.T)
                    continue
                ll = _sighting_update(kind, q, maps[k], j, poses[k], z, R)
                incr[k] += ll
                log_path[k] += ll
        seen |= set(int(j) for j in log.sensor[rows])
        lw = logw + incr
        top = lw.max()
        lse = top + math.log(np.sum(np.exp(lw - top)))
        log_ev += lse
        logw = lw - lse
        w = np.exp(logw)
        ess = 1.0 / np.sum(w * w)
        ess_h.append(ess)
        mean_h.append(_weighted_mean(maps, w, n))
        do = ess < ess_threshold * K
        res_h.append(do)
        if do:
            idx = resample_reference(w, uni[t], resample)
            poses, log_path = poses[idx].copy(), log_path[idx].copy()
            maps = [dict(maps[i]) for i in idx]
            logw = np.full(K, -math.log(K))
    mu = np.zeros((K, n, q))
    S = np.zeros((K, n, q, q))
    for k in range(K):
        for j, (m, C) in maps[k].items():
            mu[k, j], S[k, j] = m, C
    return {
        "poses": poses,
        "sensor_mean": mu,
        "sensor_cov": S,
        "log_weights": logw,
        "ess": np.array(ess_h),
        "resampled": np.array(res_h),
        "mean_history": np.array(mean_h),
        "log_path": log_path,
        "log_evidence": log_ev,
    }
