"""Robot-assisted network localization (thesis Ch.7): odometry and sighting models as JAX log densities.

Conventions (shared by the simulator, the loaders, the samplers and the filters)
---------------------------------------------------------------------------------
* A path is ``T + 1`` poses ``s_t = (x, y, theta)``; pose 0 is the robot's start and
  defines the frame: ``s_0 = (0, 0, 0)``.
* Odometry ``u_t`` (``t = 1..T``, row ``t - 1`` of a ``(T, d)`` array) is the motion from
  pose ``t - 1`` to pose ``t``: a rotation, then a translation along the new heading
  (``d = 2``, the thesis' model), optionally followed by a second rotation (``d = 3``,
  ``rotation2``: the general planar motion a real robot's integrated odometry gives).
* The odometry model (Table 7.1): each component of the true increment is the measured
  one plus zero-mean Gaussian noise with sd ``frac * |measured| + floor`` (``rot_frac`` /
  ``rot_floor`` for rotations, ``trans_frac`` / ``trans_floor`` for the translation).
  The sd is a function of the *measured* motion, so the likelihood is Gaussian in the
  true increment; the simulator draws its noise with the sd of the true motion (the two
  differ by a fraction of a per cent at the Table 7.1 levels).
  Two alternatives for real odometry (``NoiseModel`` fields, default off): a slowly varying
  bias (``odo_bias_sd``, ``models.odometry_bias``) and slip events, each residual a scale
  mixture ``(1 - p) N(0, sd^2) + p N(0, (k sd)^2)`` (``odo_slip_p``, ``odo_slip_k``,
  ``models.odometry_slip``); only the odometry term changes, the sensors' Rao-Blackwellization
  given the path does not.
* A sighting ``k`` is made at pose ``step[k]`` of sensor ``sensor[k]``:
  - ``relative_pose``: ``z = (dx, dy, dtheta)``, the sensor's pose in the robot frame,
    ``(dx, dy) = R(theta)^T (m - s_xy) + N(0, pos_sd^2 I)``,
    ``dtheta = wrap(phi - theta) + N(0, ang_sd^2)`` (sensor orientation ``phi``);
  - ``range_bearing``: ``z = (r, b)``, ``r = |m - s_xy| + N(0, pos_sd^2)``,
    ``b = wrap(atan2(m - s_xy) - theta) + N(0, ang_sd^2)``;
  - ``range`` (range-only, e.g. UWB / time-of-flight radios): ``z = (r,)``, ``r = |m - s_xy| + b_j +``
    noise, with a per-sensor offset ``b_j`` and Gaussian or heavy-tailed noise; the sensor's posterior
    given the path is a ring, so these logs are sampled by ``localization.robot.range_only``, never
    Rao-Blackwellized here (``prepare`` refuses them).
* Flat priors on the increments and the sensors (Eq. 7.1: the prior is constant).

Rao-Blackwellization (Eq. 7.4)
------------------------------
Given the path each sighting is turned into a Gaussian for the sensor position in the
world frame, ``N(m; mu_k, Sigma_k)`` with ``mu_k = s_xy + R(theta) p_k`` and
``Sigma_k = R(theta) C_k R(theta)^T``, where ``p_k, C_k`` are the sighting as a point in
the robot frame with its covariance:

* relative pose: ``p_k = (dx, dy)``, ``C_k = pos_sd^2 I``.  This is *exact*: the
  likelihood is linear-Gaussian in ``m``.  The orientation part is exact too, up to
  angle wrapping (residuals are taken about the circular mean of a sensor's readings).
* range-bearing: ``p_k = r (cos b, sin b)`` and ``C_k = J diag(pos_sd^2, ang_sd^2) J^T``
  with ``J`` the polar-to-Cartesian Jacobian *at the measured* ``(r, b)``.  This is the
  approximation: the banana-shaped range-bearing likelihood is replaced by its Gaussian
  linearised at the reading (so it does not depend on the state, and ``Sigma_k`` only
  rotates with the pose).  Its error is first order in ``pos_sd / r`` (the tangential
  width is taken at the measured range, and the radial tail reaches through the robot),
  so it is large at short range: ``tests/test_robot_model.py`` measures it against
  quadrature of the exact likelihood (about 0.1 nat at 2-4 m, order one nat inside 0.5 m).

The sensor's conditional is the product of its sightings' Gaussians, and the marginal
``log p(z | path)`` is the log of the integral of that product (``rb_logmarginal``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import jax
import jax.numpy as jnp
import numpy as np

from .odometry_bias import ar_logdensity, filter_constants
from .odometry_slip import DEFAULT_SLIP_K, slip_constants, slip_logdensity

__all__ = [
    "KINDS",
    "RB_KINDS",
    "NoiseModel",
    "RobotModel",
    "prepare",
    "wrap",
    "poses_from_increments",
    "increments_from_poses",
    "odometry_logdensity",
    "sighting_gaussians",
    "sensor_conditional",
    "rb_logmarginal",
    "rb_logdensity",
    "joint_logdensity",
    "measurement_logdensity",
    "predict_measurement",
]

KINDS = ("range_bearing", "relative_pose", "range")
RB_KINDS = ("range_bearing", "relative_pose")  # the kinds the Gaussian Rao-Blackwellization takes
_LOG2PI = math.log(2.0 * math.pi)

_LEVELS = {  # Table 7.1: measurement sd (m, rad) and motion noise (fraction of the motion)
    "low": (0.05, 0.0125, 0.025, 0.025),
    "moderate": (0.10, 0.025, 0.05, 0.05),
    "high": (0.20, 0.05, 0.10, 0.10),
}


@dataclass(frozen=True)
class NoiseModel:
    """Noise of the odometry (fractions of the motion plus floors) and of a sighting (sd).

    meas_pos_sd: sd of a sighting's position part (m): ``dx, dy`` (relative pose) or the range.
    meas_ang_sd: sd of its angular part (rad): ``dtheta`` (relative pose) or the bearing.
    """

    rot_frac: float = 0.05
    trans_frac: float = 0.05
    rot_floor: float = 1e-3
    trans_floor: float = 1e-3
    meas_pos_sd: float = 0.10
    meas_ang_sd: float = 0.025
    odo_bias_sd: float = 0.0  # sd of a slowly varying odometry bias, in units of each step's sd (0: white noise)
    odo_bias_corr: float = 0.0  # its correlation from one step to the next (models.odometry_bias)
    odo_slip_p: float = (
        0.0  # rate of slip events: each step's noise N(0, sd^2) w.p. 1 - p, N(0, (k sd)^2) w.p. p (0: off)
    )
    odo_slip_k: float = DEFAULT_SLIP_K  # a slip event's sd in nominal sds (models.odometry_slip), >= 1

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"noise.{f.name} must be a finite number, got {v!r}")
            if f.name.endswith("_frac") or f.name == "odo_bias_sd":
                if v < 0:
                    raise ValueError(f"noise.{f.name} must be >= 0, got {v}")
            elif f.name in ("odo_bias_corr", "odo_slip_p"):
                if not 0.0 <= v < 1.0:
                    raise ValueError(f"noise.{f.name} must be in [0, 1), got {v}")
            elif f.name == "odo_slip_k":
                if v < 1.0:
                    raise ValueError(f"noise.{f.name} must be >= 1 (a slip is wider than the nominal noise), got {v}")
            elif v <= 0:
                raise ValueError(f"noise.{f.name} must be > 0, got {v}")
            object.__setattr__(self, f.name, float(v))
        if self.odo_bias_sd > 0 and self.odo_slip_p > 0:
            raise ValueError(
                "noise: odo_bias_sd and odo_slip_p are two odometry models (a correlated bias, slip events); "
                f"give one, got odo_bias_sd {self.odo_bias_sd:g} and odo_slip_p {self.odo_slip_p:g}"
            )

    @property
    def correlated(self) -> bool:
        """Whether the odometry noise has the slowly varying bias (``odo_bias_sd > 0``)."""
        return self.odo_bias_sd > 0.0

    @property
    def slip(self) -> bool:
        """Whether the odometry noise is the slip-aware scale mixture (``odo_slip_p > 0``, models.odometry_slip)."""
        return self.odo_slip_p > 0.0

    @property
    def white(self) -> bool:
        """Whether the odometry noise is Table 7.1's white Gaussian (what the filters and GTSAM model)."""
        return not (self.correlated or self.slip)

    @classmethod
    def table7_1(cls, level: str, rot_floor: float = 1e-3, trans_floor: float = 1e-3) -> NoiseModel:
        """The thesis' low / moderate / high noise levels (Table 7.1; floors keep a zero motion's sd > 0)."""
        if level not in _LEVELS:
            raise ValueError(f"noise level must be one of {sorted(_LEVELS)}, got {level!r}")
        pos, ang, trans, rot = _LEVELS[level]
        return cls(
            rot_frac=rot,
            trans_frac=trans,
            rot_floor=rot_floor,
            trans_floor=trans_floor,
            meas_pos_sd=pos,
            meas_ang_sd=ang,
        )

    def odometry_sd(self, odometry) -> np.ndarray:
        """(T, d) measured odometry -> (T, d) sd of each component (columns: rotation, translation[, rotation2])."""
        u = np.asarray(odometry, float)
        frac = np.array([self.rot_frac, self.trans_frac, self.rot_frac])[: u.shape[1]]
        floor = np.array([self.rot_floor, self.trans_floor, self.rot_floor])[: u.shape[1]]
        return frac * np.abs(u) + floor

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class RobotModel:
    """The data of one log as arrays; built by :func:`prepare`.  A pytree whose leaves are the arrays and whose
    static part is ``n_sensors`` and ``kind``: pass it to jitted functions as an argument (the compiled program
    then depends on the shapes, not the data, and is reused across logs of one size)."""

    odometry: jax.Array  # (T, d) measured
    odometry_sd: jax.Array  # (T, d)
    step: jax.Array  # (K,) int32 pose index of each sighting
    sensor: jax.Array  # (K,) int32 sensor index
    z: jax.Array  # (K, 2 | 3) the readings
    p_local: jax.Array  # (K, 2) sighting as a point in the robot frame
    info_local: jax.Array  # (K, 2, 2) inverse of its covariance in the robot frame
    logdet_local: jax.Array  # (K,) log det of that covariance (range-bearing: minus 2 log r, the polar Jacobian)
    meas_sd: jax.Array  # (2,) pos_sd, ang_sd
    n_sensors: int
    kind: str
    odo_bias: jax.Array | None = None  # (T, 3) filter constants of a correlated odometry noise (odometry_bias)
    odo_slip: jax.Array | None = None  # (4,) constants of the slip-aware scale mixture (odometry_slip)

    @property
    def n_steps(self) -> int:
        return self.odometry.shape[0]


jax.tree_util.register_dataclass(
    RobotModel,
    data_fields=[
        "odometry",
        "odometry_sd",
        "step",
        "sensor",
        "z",
        "p_local",
        "info_local",
        "logdet_local",
        "meas_sd",
        "odo_bias",
        "odo_slip",
    ],
    meta_fields=["n_sensors", "kind"],
)


def prepare(odometry, step, sensor, z, kind: str, n_sensors: int, noise: NoiseModel, dtype=jnp.float32) -> RobotModel:
    """Arrays of a validated log (see ``io.robot.RobotLog``) in the model's form."""
    if kind == "range":
        raise ValueError(
            "kind 'range' (range-only sightings) has no Gaussian sensor conditional: "
            "use sensorcal_jax.localization.robot.range_only, not the Rao-Blackwellized sampler"
        )
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if not isinstance(noise, NoiseModel):
        raise ValueError(f"noise must be a NoiseModel, got {type(noise).__name__}")
    u = np.asarray(odometry, float)
    z = np.asarray(z, float)
    sd_pos, sd_ang = noise.meas_pos_sd, noise.meas_ang_sd
    if kind == "relative_pose":
        p = z[:, :2]
        cov = np.broadcast_to(np.eye(2) * sd_pos**2, (len(z), 2, 2))
    else:
        r, b = z[:, 0], z[:, 1]
        p = np.stack([r * np.cos(b), r * np.sin(b)], 1)
        J = np.stack([np.stack([np.cos(b), -r * np.sin(b)], -1), np.stack([np.sin(b), r * np.cos(b)], -1)], 1)
        cov = J @ np.diag([sd_pos**2, sd_ang**2]) @ np.swapaxes(J, 1, 2)
    info = np.linalg.inv(cov)
    logdet = np.linalg.slogdet(cov)[1]
    if kind == "range_bearing":  # density of (r, b) = Cartesian density * r: fold the Jacobian into the constant
        logdet = logdet - 2.0 * np.log(z[:, 0])
    c = lambda a: jnp.asarray(a, dtype)
    bias = None
    if noise.correlated:
        bias = c(filter_constants(len(u), noise.odo_bias_sd, noise.odo_bias_corr))
    slip = c(slip_constants(noise.odo_slip_p, noise.odo_slip_k)) if noise.slip else None
    return RobotModel(
        c(u),
        c(noise.odometry_sd(u)),
        jnp.asarray(step, jnp.int32),
        jnp.asarray(sensor, jnp.int32),
        c(z),
        c(p),
        c(info),
        c(logdet),
        c([sd_pos, sd_ang]),
        int(n_sensors),
        kind,
        bias,
        slip,
    )


def wrap(a):
    """Angle to [-pi, pi)."""
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def _rot(theta):
    """(…) angles -> rotation matrices (2, 2, …)."""
    c, s = jnp.cos(theta), jnp.sin(theta)
    return jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])


def poses_from_increments(inc):
    """(T, d, *chains) increments (rotation, translation[, rotation2]) -> (T + 1, 3, *chains) poses from (0, 0, 0)."""
    rot1, trans = inc[:, 0], inc[:, 1]
    rot2 = inc[:, 2] if inc.shape[1] > 2 else jnp.zeros_like(rot1)
    after = jnp.cumsum(rot1 + rot2, axis=0)  # heading at pose t
    heading = after - rot2  # heading during translation t
    x = jnp.cumsum(trans * jnp.cos(heading), axis=0)
    y = jnp.cumsum(trans * jnp.sin(heading), axis=0)
    body = jnp.stack([x, y, after], axis=1)
    return jnp.concatenate([jnp.zeros_like(body[:1]), body], axis=0)


def increments_from_poses(poses, d: int):
    """Inverse of :func:`poses_from_increments` ((T + 1, 3, *chains) -> (T, d, *chains)).

    d = 3: (rotation, translation, rotation2) with the rotation towards the next position;
    d = 2: rotation from the previous heading to the direction of travel, the pose headings ignored
    (in the two-component model the heading *is* the direction of travel)."""
    dxy = poses[1:, :2] - poses[:-1, :2]
    trans = jnp.sqrt(jnp.sum(dxy**2, axis=1))
    direction = jnp.arctan2(dxy[:, 1], dxy[:, 0])
    if d == 3:
        rot1 = wrap(direction - poses[:-1, 2])
        rot2 = wrap(poses[1:, 2] - direction)
        return jnp.stack([rot1, trans, rot2], axis=1)
    prev = jnp.concatenate([jnp.zeros_like(direction[:1]), direction[:-1]], axis=0)
    return jnp.stack([wrap(direction - prev), trans], axis=1)


def _bcast(a, ref):
    return a.reshape(a.shape + (1,) * (ref.ndim - a.ndim))


def odometry_logdensity(inc, model: RobotModel):
    """sum_t log N(u_t; inc_t, sd_t^2) over every component, (*chains,); with a correlated odometry noise
    (``model.odo_bias``) the residuals of each component are one Gaussian series (``models.odometry_bias``); with
    slip events (``model.odo_slip``) each residual is a two-component scale mixture (``models.odometry_slip``)."""
    u, sd = _bcast(model.odometry, inc), _bcast(model.odometry_sd, inc)
    diff = inc - u
    d = inc.shape[1]
    is_rot = jnp.array([True, False, True][:d]).reshape((1, d) + (1,) * (inc.ndim - 2))
    diff = jnp.where(is_rot, wrap(diff), diff)
    r = diff / sd
    if model.odo_bias is not None:
        return ar_logdensity(r, model.odo_bias) - jnp.sum(jnp.log(sd), axis=(0, 1))
    if model.odo_slip is not None:
        return slip_logdensity(r, model.odo_slip) - jnp.sum(jnp.log(sd), axis=(0, 1))
    return jnp.sum(-0.5 * r * r - jnp.log(sd) - 0.5 * _LOG2PI, axis=(0, 1))


def sighting_gaussians(poses, model: RobotModel):
    """World-frame Gaussians of every sighting: mu (K, 2, *c), info (K, 2, 2, *c) = R C^-1 R^T."""
    s = poses[model.step]  # (K, 3, *c)
    R = jnp.moveaxis(_rot(s[:, 2]), 2, 0)  # (K, 2, 2, *c)
    p = _bcast(model.p_local, s[:, :2])
    mu = s[:, :2] + jnp.einsum("kij...,kj...->ki...", R, p)
    info = _bcast(model.info_local, R)
    A = jnp.einsum("kij...,kjl...,kml...->kim...", R, info, R)
    return mu, A


def _seg(x, model):
    return jax.ops.segment_sum(x, model.sensor, num_segments=model.n_sensors)


def _solve2(L, v):
    """L (n, 2, 2, *c) symmetric positive definite, v (n, 2, *c): L^-1 v, and log det L."""
    a, b, d = L[:, 0, 0], L[:, 0, 1], L[:, 1, 1]
    det = a * d - b * b
    x = jnp.stack([d * v[:, 0] - b * v[:, 1], a * v[:, 1] - b * v[:, 0]], axis=1) / det[:, None]
    return x, jnp.log(det)


def _circular_terms(poses, model):
    """Relative-pose orientation part: per sighting phi_k = theta_k + dtheta_k; returns (ref, d) with
    d the residual about the sensor's circular mean ref."""
    a = poses[model.step, 2] + _bcast(model.z[:, 2], poses[model.step, 2])
    ref = jnp.arctan2(_seg(jnp.sin(a), model), _seg(jnp.cos(a), model))
    return ref, wrap(a - ref[model.sensor])


def sensor_conditional(poses, model: RobotModel):
    """Given the path, each sensor's Gaussian: mean (n, 2, *c), cov (n, 2, 2, *c); for relative pose also
    the orientation's mean and sd ((n, *c), (n,))."""
    mu, A = sighting_gaussians(poses, model)
    L = _seg(A, model)
    eta = _seg(jnp.einsum("kij...,kj...->ki...", A, mu), model)
    mean, _ = _solve2(L, eta)
    a, b, d = L[:, 0, 0], L[:, 0, 1], L[:, 1, 1]
    det = a * d - b * b
    cov = jnp.stack([jnp.stack([d, -b], 1), jnp.stack([-b, a], 1)], 1) / det[:, None, None]
    if model.kind != "relative_pose":
        return mean, cov
    ref, dv = _circular_terms(poses, model)
    count = _seg(jnp.ones(model.sensor.shape, dv.dtype), model)
    phi = wrap(ref + _seg(dv, model) / count.reshape((-1,) + (1,) * (dv.ndim - 1)))
    return mean, cov, phi, model.meas_sd[1] / jnp.sqrt(count)


def rb_logmarginal(poses, model: RobotModel):
    """log of the integral over every sensor of the product of its sightings' Gaussians, (*chains,)."""
    mu, A = sighting_gaussians(poses, model)
    L = _seg(A, model)
    eta = _seg(jnp.einsum("kij...,kj...->ki...", A, mu), model)
    mean, logdet_L = _solve2(L, eta)
    r = mu - mean[model.sensor]  # residual about the conditional mean (no cancellation)
    quad = jnp.sum(jnp.einsum("ki...,kij...,kj...->k...", r, A, r), axis=0)
    const = -0.5 * jnp.sum(model.logdet_local) - model.step.shape[0] * _LOG2PI  # sum_k log N normaliser
    out = const - 0.5 * quad + model.n_sensors * _LOG2PI - 0.5 * jnp.sum(logdet_L, axis=0)
    if model.kind == "relative_pose":
        _, dv = _circular_terms(poses, model)
        count = _seg(jnp.ones(model.sensor.shape, dv.dtype), model)
        mean_d = _seg(dv, model) / count.reshape((-1,) + (1,) * (dv.ndim - 1))
        resid = dv - mean_d[model.sensor]
        s2 = model.meas_sd[1] ** 2
        out = out + (
            -0.5 * jnp.sum(resid**2, axis=0) / s2
            - (model.step.shape[0] - model.n_sensors) * 0.5 * jnp.log(2 * jnp.pi * s2)
            - 0.5 * jnp.sum(jnp.log(count))
        )
    return out


def rb_logdensity(inc, model: RobotModel):
    """log p(path | z, u) up to a constant (Eq. 7.4): odometry + Rao-Blackwellized sensors."""
    return odometry_logdensity(inc, model) + rb_logmarginal(poses_from_increments(inc), model)


def predict_measurement(poses, sensors, model: RobotModel):
    """Noise-free readings (K, 2 | 3, *c) of sensors (n, 2 | 3, *c) from the poses."""
    s = poses[model.step]
    m = sensors[model.sensor]
    d = m[:, :2] - s[:, :2]
    if model.kind == "range_bearing":
        return jnp.stack([jnp.sqrt(jnp.sum(d * d, axis=1)), wrap(jnp.arctan2(d[:, 1], d[:, 0]) - s[:, 2])], 1)
    c, sn = jnp.cos(s[:, 2]), jnp.sin(s[:, 2])
    return jnp.stack([c * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + c * d[:, 1], wrap(m[:, 2] - s[:, 2])], 1)


def measurement_logdensity(poses, sensors, model: RobotModel):
    """Exact sighting log likelihood, (*chains,)."""
    pred = predict_measurement(poses, sensors, model)
    diff = _bcast(model.z, pred) - pred
    if model.kind == "range_bearing":
        diff = diff.at[:, 1].set(wrap(diff[:, 1]))
        sd = jnp.stack([model.meas_sd[0], model.meas_sd[1]])
    else:
        diff = diff.at[:, 2].set(wrap(diff[:, 2]))
        sd = jnp.stack([model.meas_sd[0], model.meas_sd[0], model.meas_sd[1]])
    r = diff / _bcast(sd, diff[0])
    return jnp.sum(-0.5 * r * r - _bcast(jnp.log(sd), diff[0]) - 0.5 * _LOG2PI, axis=(0, 1))


def joint_logdensity(inc, sensors, model: RobotModel):
    """log p(path, map | z, u) up to a constant (Eq. 7.1): increments (T, d, *c), sensors (n, 2 | 3, *c)."""
    return odometry_logdensity(inc, model) + measurement_logdensity(poses_from_increments(inc), sensors, model)
