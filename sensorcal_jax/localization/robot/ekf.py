"""EKF-SLAM with known correspondences for robot-assisted network localization (thesis Ch.7, the EKF of §5.1).

The state is the robot's current pose and every sensor's position ``(x, y)`` (``range_bearing``) or pose
``(x, y, phi)`` (``relative_pose``): ``3 + q n`` numbers, fixed in size so that ``lax.scan`` sees static
shapes; a sensor not yet sighted has zero mean and zero rows/columns in the covariance and a ``False``
in the ``seen`` mask.  Conventions (poses, odometry, sightings, noise) are those of
:mod:`sensorcal_jax.models.robot`.

Step ``t`` (``t = 0..T``) is: predict pose ``t`` from pose ``t - 1`` with odometry row ``t - 1``
(step 0 has no motion: pose 0 is ``(0, 0, 0)`` with zero covariance), then take the sightings made at
pose ``t`` one after another, in log order.  Prediction linearizes the rotation-translation(-rotation2)
motion at the mean, with the increment's noise ``N(0, diag(noise.odometry_sd(u)^2))`` mapped through
the motion Jacobian.  A sensor sighted for the first time is added by inverting the measurement model
at the mean (the EKF augmentation: its block is ``Js P_rr Js^T + Jz R Jz^T`` and its cross-covariance
``Js P_r.``); any later sighting is a standard update (Joseph form, angle innovations wrapped, the
heading and sensor orientations wrapped to [-pi, pi)).

``ekf_run(arrays, state, start_step, n_steps)`` runs steps ``start_step .. start_step + n_steps - 1``
from ``state`` (the filter after step ``start_step - 1``; :func:`ekf_init` for the start), so a caller
can run ``[0, 10)``, replace the mean (:func:`ekf_replace_mean`, the MCMC-corrected EKF of §4) and go
on with ``[10, 20)``; the window's bounds are traced (a ``fori_loop``), so one compiled program serves
every window of a log.  The geometry helpers here (``_motion``, ``_predict``, ...) are shared with
:mod:`.rbpf`; every function takes any leading batch axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ...io.robot import RobotLog
from ...models.robot import NoiseModel, wrap

__all__ = [
    "FilterArrays",
    "filter_arrays",
    "EKFState",
    "EKFHistory",
    "EKFResult",
    "ekf_init",
    "ekf_step",
    "ekf_run",
    "ekf_replace_mean",
    "ekf_localize",
]

_LOG2PI = math.log(2.0 * math.pi)
_EPS_R2 = 1e-12  # added to a range-bearing squared distance in the Jacobians (a pose on top of a sensor)


@partial(
    jax.tree_util.register_dataclass,
    data_fields=["odometry", "odometry_sd", "slot_sensor", "slot_z", "slot_valid", "meas_sd"],
    meta_fields=["kind", "n_sensors"],
)
@dataclass(frozen=True)
class FilterArrays:
    """A log as the filters' per-step arrays (a pytree; ``kind`` and ``n_sensors`` are static).

    Row ``t`` (``t = 0..T``) belongs to step ``t``: ``odometry[t]`` / ``odometry_sd[t]`` is the motion into
    pose ``t`` (row 0 zeros: no motion), and the ``M`` slots hold the sightings made at pose ``t`` in log
    order (``M`` the most sightings at one pose; ``slot_valid`` marks the real ones)."""

    odometry: jax.Array  # (T + 1, d)
    odometry_sd: jax.Array  # (T + 1, d)
    slot_sensor: jax.Array  # (T + 1, M) int32
    slot_z: jax.Array  # (T + 1, M, zdim)
    slot_valid: jax.Array  # (T + 1, M) bool
    meas_sd: jax.Array  # (2,) pos_sd, ang_sd
    kind: str = field(default="range_bearing")
    n_sensors: int = field(default=0)

    @property
    def n_steps(self) -> int:
        return self.odometry.shape[0] - 1

    @property
    def q(self) -> int:
        """Numbers per sensor in the state: 2 (position) or 3 (position and orientation)."""
        return 3 if self.kind == "relative_pose" else 2


def resolve_noise(log: RobotLog, noise) -> NoiseModel:
    """``noise``, else the log's own; ValueError naming ``noise`` if neither is a NoiseModel."""
    if not isinstance(log, RobotLog):
        raise ValueError(f"log must be a RobotLog, got {type(log).__name__}")
    noise = log.noise if noise is None else noise
    if noise is None:
        raise ValueError("noise: the log carries no noise model; pass noise=NoiseModel(...)")
    if not isinstance(noise, NoiseModel):
        raise ValueError(f"noise must be a NoiseModel, got {type(noise).__name__}")
    return noise


def filter_arrays(log: RobotLog, noise: NoiseModel | None = None, dtype=None) -> FilterArrays:
    """The per-step arrays of a log (``noise`` defaults to ``log.noise``; ``dtype`` to JAX's default float)."""
    noise = resolve_noise(log, noise)
    dtype = jax.dtypes.canonicalize_dtype(jnp.float64) if dtype is None else dtype
    u = np.asarray(log.odometry, float)
    T = u.shape[0]
    u_pad = np.concatenate([np.zeros((1, u.shape[1])), u])
    sd_pad = np.concatenate([np.zeros((1, u.shape[1])), noise.odometry_sd(u)])
    step = np.asarray(log.step, int)
    counts = np.bincount(step, minlength=T + 1)
    M = int(counts.max())
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(step.size) - first[step]  # position of each sighting within its pose (log order)
    z = np.asarray(log.z, float)
    sl_sensor = np.zeros((T + 1, M), np.int32)
    sl_z = np.zeros((T + 1, M, z.shape[1]))
    sl_valid = np.zeros((T + 1, M), bool)
    sl_sensor[step, slot] = np.asarray(log.sensor)
    sl_z[step, slot] = z
    sl_valid[step, slot] = True
    c = lambda a: jnp.asarray(a, dtype)
    return FilterArrays(
        c(u_pad),
        c(sd_pad),
        jnp.asarray(sl_sensor),
        c(sl_z),
        jnp.asarray(sl_valid),
        c([noise.meas_pos_sd, noise.meas_ang_sd]),
        log.kind,
        log.n_sensors,
    )


# ---------------------------------------------------------------- geometry (any leading batch axes)
def _mat(rows):
    return jnp.stack([jnp.stack(r, -1) for r in rows], -2)


def _motion(pose, inc):
    """Pose after the increment (rotation, translation[, rotation2])."""
    th = pose[..., 2] + inc[..., 0]
    rot2 = inc[..., 2] if inc.shape[-1] == 3 else 0.0
    return jnp.stack(
        [pose[..., 0] + inc[..., 1] * jnp.cos(th), pose[..., 1] + inc[..., 1] * jnp.sin(th), wrap(th + rot2)], -1
    )


def _motion_jac(pose, inc):
    """d motion / d pose (..., 3, 3) and d motion / d increment (..., 3, d)."""
    th = pose[..., 2] + inc[..., 0]
    tr, c, s = inc[..., 1], jnp.cos(th), jnp.sin(th)
    o, z = jnp.ones_like(th), jnp.zeros_like(th)
    F = _mat([[o, z, -tr * s], [z, o, tr * c], [z, z, o]])
    G = _mat([[-tr * s, c, z], [tr * c, s, z], [o, z, o]])
    return F, G[..., : inc.shape[-1]]


def _predict(kind, pose, m):
    """Noise-free reading of a sensor state m (..., q) from pose (..., 3)."""
    dx, dy, th = m[..., 0] - pose[..., 0], m[..., 1] - pose[..., 1], pose[..., 2]
    if kind == "range_bearing":
        return jnp.stack([jnp.sqrt(dx * dx + dy * dy), wrap(jnp.arctan2(dy, dx) - th)], -1)
    c, s = jnp.cos(th), jnp.sin(th)
    return jnp.stack([c * dx + s * dy, -s * dx + c * dy, wrap(m[..., 2] - th)], -1)


def _meas_jac(kind, pose, m):
    """d reading / d pose (..., zdim, 3) and d reading / d sensor state (..., zdim, q)."""
    dx, dy, th = m[..., 0] - pose[..., 0], m[..., 1] - pose[..., 1], pose[..., 2]
    o, z = jnp.ones_like(th), jnp.zeros_like(th)
    if kind == "range_bearing":
        q2 = dx * dx + dy * dy + _EPS_R2
        r = jnp.sqrt(q2)
        return (_mat([[-dx / r, -dy / r, z], [dy / q2, -dx / q2, -o]]), _mat([[dx / r, dy / r], [-dy / q2, dx / q2]]))
    c, s = jnp.cos(th), jnp.sin(th)
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    return (_mat([[-c, -s, ly], [s, -c, -lx], [z, z, -o]]), _mat([[c, s, z], [-s, c, z], [z, z, o]]))


def _inverse(kind, pose, zr):
    """Sensor state from a reading: m (..., q), d m / d pose (..., q, 3), d m / d reading (..., q, zdim)."""
    x, y, th = pose[..., 0], pose[..., 1], pose[..., 2]
    o, z0 = jnp.ones_like(th), jnp.zeros_like(th)
    if kind == "range_bearing":
        r, a = zr[..., 0], th + zr[..., 1]
        ca, sa = jnp.cos(a), jnp.sin(a)
        m = jnp.stack([x + r * ca, y + r * sa], -1)
        return m, _mat([[o, z0, -r * sa], [z0, o, r * ca]]), _mat([[ca, -r * sa], [sa, r * ca]])
    c, s = jnp.cos(th), jnp.sin(th)
    wx, wy = c * zr[..., 0] - s * zr[..., 1], s * zr[..., 0] + c * zr[..., 1]
    m = jnp.stack([x + wx, y + wy, wrap(th + zr[..., 2])], -1)
    return m, _mat([[o, z0, -wy], [z0, o, wx], [z0, z0, o]]), _mat([[c, -s, z0], [s, c, z0], [z0, z0, o]])


def _angle_index(kind) -> int:
    return 1 if kind == "range_bearing" else 2


def _innovation(kind, zr, zhat):
    d = zr - zhat
    i = _angle_index(kind)
    return d.at[..., i].set(wrap(d[..., i]))


def _meas_cov(kind, meas_sd):
    pos, ang = meas_sd[0] ** 2, meas_sd[1] ** 2
    return jnp.diag(jnp.stack([pos, ang] if kind == "range_bearing" else [pos, pos, ang]))


def _inv_small(A):
    """Inverse and determinant of (..., k, k) matrices, k = 2 or 3 (cofactors)."""
    if A.shape[-1] == 2:
        a, b, c, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1]
        det = a * d - b * c
        return _mat([[d, -b], [-c, a]]) / det[..., None, None], det
    cof = [
        [
            A[..., (i + 1) % 3, (j + 1) % 3] * A[..., (i + 2) % 3, (j + 2) % 3]
            - A[..., (i + 1) % 3, (j + 2) % 3] * A[..., (i + 2) % 3, (j + 1) % 3]
            for j in range(3)
        ]
        for i in range(3)
    ]
    det = A[..., 0, 0] * cof[0][0] + A[..., 0, 1] * cof[0][1] + A[..., 0, 2] * cof[0][2]
    adj = _mat([[cof[j][i] for j in range(3)] for i in range(3)])
    return adj / det[..., None, None], det


def _chol_small(A):
    """Lower Cholesky factor of (..., k, k) symmetric positive definite matrices, k = 2 or 3."""
    l11 = jnp.sqrt(A[..., 0, 0])
    l21 = A[..., 1, 0] / l11
    l22 = jnp.sqrt(A[..., 1, 1] - l21 * l21)
    z = jnp.zeros_like(l11)
    if A.shape[-1] == 2:
        return _mat([[l11, z], [l21, l22]])
    l31 = A[..., 2, 0] / l11
    l32 = (A[..., 2, 1] - l31 * l21) / l22
    l33 = jnp.sqrt(A[..., 2, 2] - l31 * l31 - l32 * l32)
    return _mat([[l11, z, z], [l21, l22, z], [l31, l32, l33]])


def _mm(A, B):
    """Batched product of small matrices (a broadcast-and-sum form is ~15x slower on CPU)."""
    return jnp.matmul(A, B)


def _mv(A, x):
    return jnp.matmul(A, x[..., None])[..., 0]


def _t(A):
    return jnp.swapaxes(A, -1, -2)


def _gauss_logpdf(nu, Sinv, det):
    k = nu.shape[-1]
    return -0.5 * jnp.sum(nu * _mv(Sinv, nu), -1) - 0.5 * jnp.log(det) - 0.5 * k * _LOG2PI


# ---------------------------------------------------------------- the filter
class EKFState(NamedTuple):
    """The filter after a step: mean (3 + q n,), cov (3 + q n, 3 + q n), seen (n,) bool."""

    mean: jax.Array
    cov: jax.Array
    seen: jax.Array


class EKFHistory(NamedTuple):
    """Per-step record (leading axis: the steps run): the pose, and every sensor's position (zeros where unseen)."""

    pose_mean: jax.Array  # (S, 3)
    pose_cov: jax.Array  # (S, 3, 3)
    sensor_mean: jax.Array  # (S, n, 2)
    sensor_cov: jax.Array  # (S, n, 2, 2)
    seen: jax.Array  # (S, n) bool


def ekf_init(arrays: FilterArrays) -> EKFState:
    """The state before step 0: pose (0, 0, 0) with zero covariance, no sensor seen."""
    D = 3 + arrays.q * arrays.n_sensors
    dt = arrays.odometry.dtype
    return EKFState(jnp.zeros(D, dt), jnp.zeros((D, D), dt), jnp.zeros(arrays.n_sensors, bool))


def _ekf_sighting(arrays, R, state, j, zr, valid):
    mean, P, seen = state
    kind, q = arrays.kind, arrays.q
    D = mean.shape[0]
    o = (3 + q * j).astype(jnp.int32)
    z0 = jnp.zeros((), jnp.int32)
    pose = mean[:3]
    # first sighting: augment by inverting the measurement model
    m0, Js, Jz = _inverse(kind, pose, zr)
    B = Js @ P[:3]  # (q, D) cross-covariance with the whole state
    Pjj = Js @ P[:3, :3] @ Js.T + Jz @ R @ Jz.T
    P_init = lax.dynamic_update_slice(lax.dynamic_update_slice(P, B, (o, z0)), B.T, (z0, o))
    P_init = lax.dynamic_update_slice(P_init, Pjj, (o, o))
    mean_init = lax.dynamic_update_slice(mean, m0, (o,))
    # later sightings: standard EKF update
    mj = lax.dynamic_slice(mean, (o,), (q,))
    Hs, Hm = _meas_jac(kind, pose, mj)
    H = lax.dynamic_update_slice(jnp.zeros((R.shape[0], D), P.dtype).at[:, :3].set(Hs), Hm, (z0, o))
    nu = _innovation(kind, zr, _predict(kind, pose, mj))
    Sinv, _ = _inv_small(H @ P @ H.T + R)
    K = P @ H.T @ Sinv
    IKH = jnp.eye(D, dtype=P.dtype) - K @ H
    P_upd = IKH @ P @ IKH.T + K @ R @ K.T
    P_upd = 0.5 * (P_upd + P_upd.T)
    mean_upd = mean + K @ nu
    mean_upd = mean_upd.at[2].set(wrap(mean_upd[2]))
    if q == 3:
        mean_upd = mean_upd.at[o + 2].set(wrap(mean_upd[o + 2]))
    is_init, is_upd = valid & ~seen[j], valid & seen[j]
    mean = jnp.where(is_init, mean_init, jnp.where(is_upd, mean_upd, mean))
    P = jnp.where(is_init, P_init, jnp.where(is_upd, P_upd, P))
    return EKFState(mean, P, seen.at[j].set(seen[j] | valid))


def ekf_step(arrays: FilterArrays, state: EKFState, t) -> tuple[EKFState, EKFHistory]:
    """One step (traceable; ``t`` may be traced): predict pose ``t``, then every sighting at pose ``t``."""
    kind, q, n = arrays.kind, arrays.q, arrays.n_sensors
    mean, P, seen = state
    u, sd = arrays.odometry[t], arrays.odometry_sd[t]
    F, G = _motion_jac(mean[:3], u)
    Prr = F @ P[:3, :3] @ F.T + (G * sd**2) @ G.T
    P = P.at[:3, 3:].set(F @ P[:3, 3:]).at[3:, :3].set((F @ P[:3, 3:]).T).at[:3, :3].set(Prr)
    state = EKFState(mean.at[:3].set(_motion(mean[:3], u)), P, seen)
    R = _meas_cov(kind, arrays.meas_sd)

    def slot(st, x):
        return _ekf_sighting(arrays, R, st, *x), None

    state, _ = lax.scan(slot, state, (arrays.slot_sensor[t], arrays.slot_z[t], arrays.slot_valid[t]))
    mean, P, seen = state
    idx = 3 + q * jnp.arange(n)[:, None] + jnp.arange(2)  # (n, 2) state index of each sensor's position
    rec = EKFHistory(mean[:3], P[:3, :3], mean[idx], P[idx[:, :, None], idx[:, None, :]], seen)
    return state, rec


@jax.jit
def _ekf_run(arrays, state, start, stop):
    """Steps [start, stop) (traced bounds: one program per log shape); the record has a row for every step."""
    n, T1, dt = arrays.n_sensors, arrays.n_steps + 1, state.mean.dtype
    hist = EKFHistory(
        jnp.zeros((T1, 3), dt),
        jnp.zeros((T1, 3, 3), dt),
        jnp.zeros((T1, n, 2), dt),
        jnp.zeros((T1, n, 2, 2), dt),
        jnp.zeros((T1, n), bool),
    )

    def body(t, carry):
        st, rec = ekf_step(arrays, carry[0], t)
        return st, jax.tree_util.tree_map(lambda a, r: a.at[t].set(r), carry[1], rec)

    return lax.fori_loop(start, stop, body, (state, hist))


def ekf_run(arrays: FilterArrays, state: EKFState, start_step: int, n_steps: int) -> tuple[EKFState, EKFHistory]:
    """Steps ``start_step .. start_step + n_steps - 1`` from ``state`` (the filter after step
    ``start_step - 1``): the final state and the per-step record of those steps.  The bounds are traced,
    so every window of one log runs the same compiled program."""
    T = arrays.n_steps
    for name, v in (("start_step", start_step), ("n_steps", n_steps)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"{name} must be an integer, got {v!r}")
    if n_steps < 1 or start_step < 0 or start_step + n_steps > T + 1:
        raise ValueError(
            f"steps [start_step, start_step + n_steps) = [{start_step}, {start_step + n_steps}) "
            f"must lie in [0, {T + 1}) with n_steps >= 1"
        )
    state, hist = _ekf_run(arrays, state, jnp.int32(start_step), jnp.int32(start_step + n_steps))
    return state, EKFHistory(*(h[start_step : start_step + n_steps] for h in hist))


def ekf_replace_mean(arrays: FilterArrays, state: EKFState, pose=None, sensors=None) -> EKFState:
    """The state with its mean replaced (covariance kept): ``pose`` (3,) the current pose, ``sensors`` (n, 2)
    positions or (n, q) full sensor states; sensors not yet seen keep their zero mean."""
    mean = state.mean
    q, n = arrays.q, arrays.n_sensors
    if pose is not None:
        pose = jnp.asarray(pose, mean.dtype)
        if pose.shape != (3,):
            raise ValueError(f"pose must have shape (3,), got {pose.shape}")
        mean = mean.at[:3].set(pose.at[2].set(wrap(pose[2])))
    if sensors is not None:
        s = jnp.asarray(sensors, mean.dtype)
        if s.ndim != 2 or s.shape[0] != n or s.shape[1] not in (2, q):
            raise ValueError(f"sensors must have shape ({n}, 2) or ({n}, {q}), got {s.shape}")
        block = mean[3:].reshape(n, q)
        new = block.at[:, : s.shape[1]].set(s)
        if s.shape[1] == 3:
            new = new.at[:, 2].set(wrap(new[:, 2]))
        mean = mean.at[3:].set(jnp.where(state.seen[:, None], new, block).reshape(-1))
    return state._replace(mean=mean)


@dataclass(frozen=True)
class EKFResult:
    """The EKF's final estimate and per-step history (NumPy arrays; ``seen_history`` marks sensors seen by
    each step, whose rows in the histories are zero before)."""

    sensor_mean: np.ndarray  # (n, 2)
    sensor_cov: np.ndarray  # (n, 2, 2)
    pose_mean: np.ndarray  # (T + 1, 3)
    pose_cov: np.ndarray  # (T + 1, 3, 3)
    sensor_mean_history: np.ndarray  # (T + 1, n, 2)
    sensor_cov_history: np.ndarray  # (T + 1, n, 2, 2)
    seen_history: np.ndarray  # (T + 1, n) bool
    state: EKFState  # the final joint mean and covariance
    kind: str

    def __repr__(self) -> str:
        return f"EKFResult({self.sensor_mean.shape[0]} sensors, {self.pose_mean.shape[0] - 1} steps, {self.kind})"

    @property
    def sensor_orientation(self) -> np.ndarray | None:
        """relative_pose: each sensor's orientation mean (n,) and variance (n,); None for range_bearing."""
        if self.kind != "relative_pose":
            return None
        mean, cov = np.asarray(self.state.mean[3:]).reshape(-1, 3), np.asarray(self.state.cov)
        idx = 3 + 3 * np.arange(mean.shape[0]) + 2
        return mean[:, 2], cov[idx, idx]

    def sensor_joint_cov(self) -> np.ndarray:
        """(2n, 2n) joint covariance of every sensor's position (x0, y0, x1, y1, ...)."""
        q = 3 if self.kind == "relative_pose" else 2
        n = self.sensor_mean.shape[0]
        idx = (3 + q * np.arange(n)[:, None] + np.arange(2)).reshape(-1)
        return np.asarray(self.state.cov)[np.ix_(idx, idx)]

    def sample_sensors(self, key, n: int) -> np.ndarray:
        """n sensor maps (n, n_sensors, 2) drawn from the joint Gaussian of the sensor positions (Fig. 7.4c);
        ``key``: an integer seed (``numpy.random.default_rng``) or a JAX PRNG key."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        mean = self.sensor_mean.reshape(-1).astype(float)
        cov = self.sensor_joint_cov().astype(float)
        w, V = np.linalg.eigh(0.5 * (cov + cov.T))
        if isinstance(key, (bool, np.bool_)):
            raise ValueError(f"key must be an integer seed or a JAX PRNG key, got {key!r}")
        if isinstance(key, (int, np.integer)):
            eps = np.random.default_rng(int(key)).standard_normal((int(n), mean.size))
        else:
            eps = np.asarray(jax.random.normal(key, (int(n), mean.size)), float)
        return (mean + (eps * np.sqrt(np.clip(w, 0, None))) @ V.T).reshape(int(n), -1, 2)


def ekf_localize(log: RobotLog, noise: NoiseModel | None = None) -> EKFResult:
    """Run the EKF over a whole log (``noise`` defaults to ``log.noise``)."""
    arrays = filter_arrays(log, noise)
    state, h = ekf_run(arrays, ekf_init(arrays), 0, arrays.n_steps + 1)
    a = lambda x: np.asarray(x)
    return EKFResult(
        a(h.sensor_mean[-1]),
        a(h.sensor_cov[-1]),
        a(h.pose_mean),
        a(h.pose_cov),
        a(h.sensor_mean),
        a(h.sensor_cov),
        a(h.seen),
        state,
        log.kind,
    )
