"""Range-only robot logs (Ch.7 with UWB / time-of-flight radios): keyframed odometry and ranges to beacons.

The model
---------
* **Path.** The log's odometry rows (conventions of :mod:`sensorcal_jax.models.robot`) are composed into
  *keyframe steps*: pose 0, then a keyframe at a sighting's pose whenever at least ``keyframe_rows`` rows
  have passed since the last one (:func:`keyframes`).  A keyframe step's measured relative pose
  ``D_k = (dx, dy, dtheta)`` is the composition of its rows' measured motions and its covariance
  ``Sigma_k`` the rows' covariances carried through the composition to first order (each row Gaussian in
  (rotation, translation[, rotation2]) with sd ``NoiseModel.odometry_sd``; a zero-length row's Jacobian
  takes ``|translation|`` floored at its sd, as ``gtsam_ml`` does).  The true step is ``D_k + L_k w_k``
  with ``L_k`` the Cholesky factor of ``Sigma_k``: ``w_k ~ N(0, s^2 I)`` are the path's coordinates, ``s`` the
  **odometry noise scale** (fixed per run, ``RangePrior.odo_scale``; candidates compared by the evidence).
  Approximations, documented and measured in the tests: a step is Gaussian in the composed relative pose
  (the standard preintegration / ``BetweenFactor`` approximation; exact composition of the rows'
  measured motions); a sighting between keyframes sits at its keyframe composed with the rows' *measured*
  motion since (the noise of those few rows, a few cm at 10 rows, is neglected).
* **Slip-aware odometry** (``odometry="slip"``): each step's noise is a two-component scale mixture,
  ``(1 - q_k) N(0, Sigma_k) + q_k N(0, kappa^2 Sigma_k)`` marginalised per step, with ``q_k = 1 - (1 -
  slip_rate)^rows_k`` (a per-row slip probability) and ``kappa = slip_scale``.
* **Ranges.** ``r_i = |m_j - q_i| + b_j + e_i`` for sighting ``i`` of beacon ``j`` from position ``q_i``;
  ``b_j`` the beacon's **range offset** (antenna delay; prior N(0, ``offset_sd^2``); ``offsets=False`` fixes
  it at 0); ``e_i`` Gaussian or Student-t (``noise="student"``, ``nu`` degrees of freedom) with scale
  ``sigma``, sampled (log-uniform prior on [``SIGMA``]).
* **Beacons**: flat prior (Eq. 7.1); the frame is pose 0's.

* **Range scale** (``scale``): ranges read ``(1 + kappa)`` times the distance (the ranging radios' clock;
  prior N(0, ``scale_sd^2``)), so ``r_i = (1 + kappa) |m_j - q_i| + b_j + e_i``.
* **Heading bias** (``bias``): a constant ``beta`` added to every odometry row's rotation (a gyro's drift;
  prior N(0, ``bias_sd^2``)), entering the measured steps to first order (``D + beta G``).  The state holds it
  as the heading drift over the whole log, ``beta * rows`` (rad), and kappa in per cent (``KAPPA_UNIT``):
  coordinates of order one, so the Hessian is not 10^12 times stiffer along them than along the rest.

The state is one flat vector ``theta = [w (Tk * 3), m (n * 2), b (n), log sigma, log s, beta, kappa]``
(``pack`` / ``unpack``); :func:`logdensity` is its log posterior up to the beacons' flat prior's constant, in JAX,
batched over leading axes of ``theta``.  ``models.robot_range_reference`` is the exact NumPy reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .robot import NoiseModel

__all__ = [
    "RangeVariant",
    "RangePrior",
    "RangeData",
    "Parts",
    "VARIANTS",
    "keyframes",
    "build_data",
    "compose_rows",
    "pack",
    "unpack",
    "logdensity",
    "keyframe_poses",
    "sighting_positions",
    "predicted_ranges",
    "innovations",
    "active",
    "inactive_value",
    "inactive_logprior",
    "offset_logprior",
    "offset_precision_root",
]

_LOG2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class RangeVariant:
    """Which noise model: ``noise`` "gaussian" | "student"; ``odometry`` "gaussian" | "slip"; ``offsets`` (a
    range offset per beacon); ``bias`` (a constant heading bias per odometry row, a gyro's drift); ``scale`` (a
    range scale error common to every range: the ranging radios' clock); ``correlated`` (a beacon's range errors
    an AR(1) series in time: multipath persists while the robot moves past)."""

    noise: str = "student"
    odometry: str = "gaussian"
    offsets: bool = True
    bias: bool = True
    scale: bool = True
    correlated: bool = True

    def __post_init__(self):
        if self.noise not in ("gaussian", "student"):
            raise ValueError(f"range noise must be 'gaussian' or 'student', got {self.noise!r}")
        if self.odometry not in ("gaussian", "slip"):
            raise ValueError(f"odometry noise must be 'gaussian' or 'slip', got {self.odometry!r}")
        for k in ("offsets", "bias", "scale", "correlated"):
            if not isinstance(getattr(self, k), bool):
                raise ValueError(f"{k} must be true or false, got {getattr(self, k)!r}")

    @property
    def name(self) -> str:
        flags = [k for k in ("offsets", "bias", "scale", "correlated") if getattr(self, k)]
        return "+".join([self.noise, self.odometry] + flags)

    @classmethod
    def parse(cls, name: str) -> RangeVariant:
        parts = str(name).split("+")
        extra = parts[2:]
        flags = ("offsets", "bias", "scale", "correlated")
        if len(parts) < 2 or len(set(extra)) != len(extra) or not set(extra) <= set(flags):
            raise ValueError(f"range variant must read NOISE+ODOMETRY[+{']['.join(flags)}], got {name!r}")
        return cls(parts[0], parts[1], *(k in extra for k in flags))


VARIANTS = tuple(RangeVariant(n, o) for n in ("gaussian", "student") for o in ("gaussian", "slip"))


@dataclass(frozen=True)
class RangePrior:
    """Priors and fixed constants (documented defaults; each a config key).

    offset_sd, offset_spread: the beacons' range offsets share a common part (the robot's own radio's delay
    enters every range) and differ by their own radios': ``b_j = c + d_j``, ``c ~ N(0, offset_sd^2)``, ``d_j ~
    N(0, offset_spread^2)``, i.e. ``b ~ N(0, offset_spread^2 I + offset_sd^2 1 1^T)`` (m): a few metres in
    common, units of one make within about a metre of each other.
    sigma: [lo, hi] (m) of the range noise scale's log-uniform prior.
    odo_scale: the odometry noise scale s, fixed (1: the nominal NoiseModel).  Not sampled: with the path's
    coordinates N(0, s^2 I) the joint mode runs to s -> 0 (the funnel of a hierarchical scale), so a scale is a
    candidate the evidence compares (``range_only`` settings' ``odometry_scales``).
    nu: Student-t degrees of freedom; slip_rate: per-row slip probability; slip_scale: a slip's sd factor.
    bias_sd: sd (rad per odometry row) of the heading bias, N(0, bias_sd^2).
    scale_sd: sd of the range scale error kappa (ranges read (1 + kappa) times the distance), N(0, scale_sd^2).
    tau: [lo, hi] (odometry rows) of the range errors' correlation time's log-uniform prior.
    """

    offset_sd: float = 5.0
    offset_spread: float = 1.0
    bias_sd: float = 0.01
    scale_sd: float = 0.1
    tau: tuple = (1.0, 1000.0)
    sigma: tuple = (0.01, 20.0)
    odo_scale: float = 1.0
    nu: float = 4.0
    slip_rate: float = 0.002
    slip_scale: float = 10.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("sigma", "tau"):
                ok = isinstance(v, (tuple, list)) and len(v) == 2 and all(_num(x) and x > 0 for x in v)
                if not ok or not v[0] < v[1]:
                    raise ValueError(f"prior.{f.name} must be [lo, hi] with 0 < lo < hi, got {v!r}")
                object.__setattr__(self, f.name, (float(v[0]), float(v[1])))
            elif not _num(v) or v <= 0 or (f.name == "slip_rate" and v >= 1):
                raise ValueError(f"prior.{f.name} must be a number > 0{' and < 1' * (f.name == 'slip_rate')}")
            else:
                object.__setattr__(self, f.name, float(v))


def _num(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


@dataclass(frozen=True)
class RangeData:
    """A log in the model's form (a pytree; ``n_steps``, ``n_beacons`` static).

    D (Tk, 3) measured keyframe steps and G (Tk, 3) their derivative in the heading bias; L (Tk, 3, 3)
    Cholesky factors of their nominal covariances; logdet_L (Tk,); slip_q (Tk,) slip probability per step;
    kf (K,) keyframe index (0 = pose 0) of each sighting; delta (K, 2) its measured offset in that
    keyframe's frame and g (K, 2) its derivative in the bias; beacon (K,); r (K,) ranges; prev (K,) the
    beacon's previous sighting (its own index for the first) and gap (K,) the rows since it (1e9 for the first).
    """

    D: jax.Array
    G: jax.Array
    L: jax.Array
    logdet_L: jax.Array
    slip_q: jax.Array
    kf: jax.Array
    delta: jax.Array
    g: jax.Array
    beacon: jax.Array
    r: jax.Array
    prev: jax.Array
    gap: jax.Array
    rows: jax.Array
    n_steps: int
    n_beacons: int

    @property
    def dim(self) -> int:
        return 3 * self.n_steps + 3 * self.n_beacons + 5


jax.tree_util.register_dataclass(
    RangeData,
    data_fields=["D", "G", "L", "logdet_L", "slip_q", "kf", "delta", "g", "beacon", "r", "prev", "gap", "rows"],
    meta_fields=["n_steps", "n_beacons"],
)


def keyframes(step, n_rows: int, keyframe_rows: int) -> np.ndarray:
    """Pose indices of the keyframes: 0, then each sighting step at least ``keyframe_rows`` after the last."""
    if isinstance(keyframe_rows, bool) or not isinstance(keyframe_rows, (int, np.integer)) or keyframe_rows < 1:
        raise ValueError(f"keyframe_rows must be a positive integer, got {keyframe_rows!r}")
    out = [0]
    for s in np.unique(np.asarray(step, int)):
        if s - out[-1] >= keyframe_rows:
            out.append(int(s))
    if out[-1] > n_rows:
        raise ValueError(f"a sighting step {out[-1]} lies beyond the last pose {n_rows}")
    return np.asarray(out, int)


def _row_motion(u, sd):
    """Rows (R, d) and their sds -> relative poses (R, 3) and covariances (R, 3, 3) (first order)."""
    rot1, trans = u[:, 0], u[:, 1]
    rot2 = u[:, 2] if u.shape[1] > 2 else np.zeros_like(rot1)
    rel = np.stack([trans * np.cos(rot1), trans * np.sin(rot1), rot1 + rot2], 1)
    t_eff = np.maximum(np.abs(trans), sd[:, 1])
    R = len(u)
    J = np.zeros((R, 3, u.shape[1]))
    J[:, 0, 0], J[:, 0, 1] = -t_eff * np.sin(rot1), np.cos(rot1)
    J[:, 1, 0], J[:, 1, 1] = t_eff * np.cos(rot1), np.sin(rot1)
    J[:, 2, 0] = 1.0
    if u.shape[1] > 2:
        J[:, 2, 2] = 1.0
    Q = np.einsum("rij,rj,rkj->rik", J, sd**2, J)
    return rel, Q


def compose_rows(rel, Q):
    """Compose relative poses (R, 3) with covariances (R, 3, 3): (3,) and (3, 3), first-order propagation.
    Also returns the running compositions (R + 1, 3), the first the identity."""
    acc, S = np.zeros(3), np.zeros((3, 3))
    run = [acc.copy()]
    for d, q in zip(rel, Q):
        c, s = math.cos(acc[2]), math.sin(acc[2])
        A = np.array([[1.0, 0.0, -s * d[0] - c * d[1]], [0.0, 1.0, c * d[0] - s * d[1]], [0.0, 0.0, 1.0]])
        B = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        S = A @ S @ A.T + B @ q @ B.T
        acc = np.array([acc[0] + c * d[0] - s * d[1], acc[1] + s * d[0] + c * d[1], acc[2] + d[2]])
        run.append(acc.copy())
    return acc, S, np.asarray(run)


def build_data(log, noise: NoiseModel, keyframe_rows: int = 10, prior: RangePrior = RangePrior(), dtype=jnp.float32):
    """(RangeData, keyframe pose indices) of a range-only ``RobotLog`` with the nominal odometry noise."""
    if log.kind != "range":
        raise ValueError(f"the range-only model takes kind 'range' logs, got {log.kind!r}")
    if not isinstance(noise, NoiseModel):
        raise ValueError(f"noise must be a NoiseModel, got {type(noise).__name__}")
    u = np.asarray(log.odometry, float)
    sd = noise.odometry_sd(u)
    kfs = keyframes(log.step, len(u), keyframe_rows)
    step = np.asarray(log.step, int)
    kf = np.searchsorted(kfs, step, side="right") - 1
    D, L, q, delta = _compose(u, sd, kfs, step, kf, prior.slip_rate)
    eps = 1e-6  # the heading bias enters each row's last rotation: derivatives by a forward difference
    ub = u.copy()
    ub[:, -1 if u.shape[1] > 2 else 0] += eps
    Db, _, _, deltab = _compose(ub, sd, kfs, step, kf, prior.slip_rate)
    Tk = len(kfs) - 1
    prev, gap = _previous(step, np.asarray(log.sensor, int))
    c = lambda a: jnp.asarray(a, dtype)
    rows = float(len(u))  # the bias coordinate is the drift over the log: G and g per unit of it
    data = RangeData(
        c(D),
        c((Db - D) / eps / rows),
        c(L),
        c(np.log(np.abs(np.diagonal(L, axis1=1, axis2=2))).sum(1)),
        c(q),
        jnp.asarray(kf, jnp.int32),
        c(delta),
        c((deltab - delta) / eps / rows),
        jnp.asarray(log.sensor, jnp.int32),
        c(np.asarray(log.z, float)[:, 0]),
        jnp.asarray(prev, jnp.int32),
        c(gap),
        c(rows),
        Tk,
        int(log.n_sensors),
    )
    return data, kfs


def _compose(u, sd, kfs, step, kf, slip_rate):
    """Keyframe steps D (Tk, 3), Cholesky factors L (Tk, 3, 3), slip probabilities (Tk,) and every
    sighting's measured offset from its keyframe (K, 2), from rows u (T, d) with sds sd."""
    rel, Q = _row_motion(u, sd)
    D, L, q = [], [], []
    for a, b in zip(kfs[:-1], kfs[1:]):
        d, S, _ = compose_rows(rel[a:b], Q[a:b])
        D.append(d)
        L.append(np.linalg.cholesky(S + 1e-12 * np.eye(3)))
        q.append(1.0 - (1.0 - slip_rate) ** (b - a))
    delta = np.zeros((len(step), 2))
    for k in np.unique(kf):  # measured offset from the keyframe to each of its sightings
        rows = np.flatnonzero(kf == k)
        end = step[rows].max()
        _, _, run = compose_rows(rel[kfs[k] : end], Q[kfs[k] : end])
        delta[rows] = run[step[rows] - kfs[k], :2]
    Tk = len(kfs) - 1
    return np.asarray(D).reshape(Tk, 3), np.asarray(L).reshape(Tk, 3, 3), np.asarray(q), delta


class Parts(NamedTuple):
    """The state's parts: w (…, Tk, 3), m (…, n, 2), b (…, n) and the globals (…,)."""

    w: jax.Array
    m: jax.Array
    b: jax.Array
    log_sigma: jax.Array
    log_scale: jax.Array
    bias: jax.Array
    kappa: jax.Array
    log_tau: jax.Array


#: the globals' places at the end of theta
LOG_SIGMA, LOG_SCALE, BIAS, KAPPA, LOG_TAU = -5, -4, -3, -2, -1
KAPPA_UNIT = 0.01  # the range scale coordinate is in per cent


def pack(p: Parts):
    """Parts -> theta (…, dim)."""
    lead = jnp.shape(p.log_sigma)
    flat = lambda a: jnp.reshape(jnp.asarray(a), lead + (-1,))
    return jnp.concatenate([flat(a) for a in p], -1)


def unpack(theta, data: RangeData) -> Parts:
    """theta (…, dim) -> Parts."""
    T, n = data.n_steps, data.n_beacons
    lead = theta.shape[:-1]
    w = theta[..., : 3 * T].reshape(lead + (T, 3))
    m = theta[..., 3 * T : 3 * T + 2 * n].reshape(lead + (n, 2))
    b = theta[..., 3 * T + 2 * n : 3 * T + 3 * n]
    return Parts(w, m, b, *(theta[..., i] for i in range(-5, 0)))


def keyframe_poses(w, bias, data: RangeData):
    """(…, Tk + 1, 3) keyframe poses from pose 0 = (0, 0, 0)."""
    D = data.D + jnp.asarray(bias)[..., None, None] * data.G
    steps = D + jnp.einsum("kij,...kj->...ki", data.L, w)
    head = jnp.cumsum(steps[..., 2], axis=-1)
    before = jnp.concatenate([jnp.zeros_like(head[..., :1]), head[..., :-1]], -1)
    c, s = jnp.cos(before), jnp.sin(before)
    x = jnp.cumsum(c * steps[..., 0] - s * steps[..., 1], axis=-1)
    y = jnp.cumsum(s * steps[..., 0] + c * steps[..., 1], axis=-1)
    body = jnp.stack([x, y, head], -1)
    return jnp.concatenate([jnp.zeros_like(body[..., :1, :]), body], -2)


def sighting_positions(poses, bias, data: RangeData):
    """(…, K, 2): where each range was measured (keyframe pose composed with the measured offset)."""
    p = poses[..., data.kf, :]
    c, s = jnp.cos(p[..., 2]), jnp.sin(p[..., 2])
    delta = data.delta + jnp.asarray(bias)[..., None, None] * data.g
    dx, dy = delta[..., 0], delta[..., 1]
    return jnp.stack([p[..., 0] + c * dx - s * dy, p[..., 1] + s * dx + c * dy], -1)


def predicted_ranges(theta, data: RangeData, variant: RangeVariant):
    """(…, K) noise-free ranges at theta (the offsets and the bias where the variant has them)."""
    p = unpack(theta, data)
    bias = p.bias if variant.bias else jnp.zeros_like(p.bias)
    q = sighting_positions(keyframe_poses(p.w, bias, data), bias, data)
    d = p.m[..., data.beacon, :] - q
    dist = jnp.sqrt(jnp.sum(d * d, -1) + 1e-12)
    if variant.scale:
        dist = dist * (1.0 + KAPPA_UNIT * p.kappa[..., None])
    return dist + p.b[..., data.beacon] if variant.offsets else dist


def offset_precision_root(n: int, prior: RangePrior) -> np.ndarray:
    """U (n, n) with U^T U the precision of the offsets' prior covariance tau^2 I + s0^2 1 1^T."""
    C = prior.offset_spread**2 * np.eye(n) + prior.offset_sd**2 * np.ones((n, n))
    return np.linalg.cholesky(np.linalg.inv(C)).T


def offset_logprior(b, prior: RangePrior):
    """log N(b; 0, tau^2 I + s0^2 1 1^T), (…,), in closed form."""
    n = b.shape[-1]
    t2, s2 = prior.offset_spread**2, prior.offset_sd**2
    quad = (jnp.sum(b * b, -1) - s2 * jnp.sum(b, -1) ** 2 / (t2 + n * s2)) / t2
    logdet = n * math.log(t2) + math.log1p(n * s2 / t2)
    return -0.5 * quad - 0.5 * logdet - 0.5 * n * _LOG2PI


def innovations(theta, data: RangeData, variant: RangeVariant):
    """Standardised range errors u (…, K) and the log of their scales (…, K): ``e_i / sigma`` (independent), or
    the AR(1) innovations ``(e_i - rho_i e_prev) / (sigma sqrt(1 - rho_i^2))``, ``rho_i = exp(-gap_i / tau)``."""
    p = unpack(theta, data)
    e = data.r - predicted_ranges(theta, data, variant)
    sigma = jnp.exp(p.log_sigma)[..., None]
    if not variant.correlated:
        return e / sigma, jnp.broadcast_to(jnp.log(sigma), e.shape)
    rho = jnp.exp(-data.gap / jnp.exp(p.log_tau)[..., None])  # 0 for a first sighting (gap inf)
    sd = sigma * jnp.sqrt(jnp.maximum(1.0 - rho * rho, 1e-12))
    return (e - rho * e[..., data.prev]) / sd, jnp.log(sd)


def _previous(step, sensor):
    """Each sighting's previous sighting of its sensor (itself for the first) and the rows between (inf)."""
    prev = np.arange(len(step))
    gap = np.full(len(step), 1e9)  # "never": rho = 0 with a finite gradient
    last = {}
    for i, (s, j) in enumerate(zip(step, sensor)):
        if j in last:
            prev[i] = last[j]
            gap[i] = max(float(s - step[last[j]]), 0.5)  # two ranges at one pose: half a row apart
        last[j] = i
    return prev, gap


def active(variant: RangeVariant, data: RangeData) -> np.ndarray:
    """(dim,) bool: the coordinates the variant's likelihood uses; the others (an offset, the bias, the range
    scale or the correlation time a variant leaves out) keep their prior alone and are held at
    :func:`inactive_value` by the optimiser and the sampler."""
    out = np.ones(data.dim, bool)
    out[data.dim + LOG_SCALE] = False  # a fixed constant (RangePrior.odo_scale), never a free coordinate
    T, n = data.n_steps, data.n_beacons
    if not variant.offsets:
        out[3 * T + 2 * n : 3 * T + 3 * n] = False
    for flag, i in (("bias", BIAS), ("scale", KAPPA), ("correlated", LOG_TAU)):
        if not getattr(variant, flag):
            out[data.dim + i] = False
    return out


def inactive_value(data: RangeData, prior: RangePrior) -> np.ndarray:
    """(dim,) where each inactive coordinate is held (the centre of its prior; other entries 0)."""
    v = np.zeros(data.dim)
    v[data.dim + LOG_TAU] = 0.5 * (math.log(prior.tau[0]) + math.log(prior.tau[1]))
    v[data.dim + LOG_SCALE] = math.log(prior.odo_scale)
    return v


def inactive_logprior(variant: RangeVariant, data: RangeData, prior: RangePrior) -> float:
    """The log prior density of the inactive coordinates at :func:`inactive_value` (a proper prior: integrated
    out it contributes nothing to the evidence, so the Laplace evidence subtracts it)."""
    out = 0.0
    n = data.n_beacons
    if not variant.offsets:
        out += float(offset_logprior(jnp.zeros(n), prior))
    if not variant.bias:
        out += -math.log(prior.bias_sd * float(data.rows)) - 0.5 * _LOG2PI
    if not variant.scale:
        out += -math.log(prior.scale_sd / KAPPA_UNIT) - 0.5 * _LOG2PI
    if not variant.correlated:
        out += -math.log(math.log(prior.tau[1]) - math.log(prior.tau[0]))
    return out


def _log_uniform(x, bounds):
    """log-uniform prior on exp(x) in bounds, as a density in x: constant inside, -inf outside."""
    lo, hi = math.log(bounds[0]), math.log(bounds[1])
    return jnp.where((x >= lo) & (x <= hi), -math.log(hi - lo), -jnp.inf)


def logdensity(theta, data: RangeData, variant: RangeVariant, prior: RangePrior = RangePrior()):
    """log p(theta | ranges, odometry) up to the beacons' flat prior, (…,)."""
    w, _, b, log_sigma, log_scale, bias, kappa, log_tau = unpack(theta, data)
    # w = L^-1 (step - D) ~ N(0, s^2 I) (centred in s: the scale has a proper mode); the Jacobian det L of
    # the steps' density is a constant (logdet_L), left out
    sq = jnp.sum(w * w, -1) * jnp.exp(-2.0 * log_scale)[..., None]  # (…, Tk)
    gauss = -0.5 * sq - 1.5 * _LOG2PI - 3.0 * log_scale[..., None]
    if variant.odometry == "slip":
        k = prior.slip_scale
        slip = -0.5 * sq / k**2 - 1.5 * _LOG2PI - 3.0 * math.log(k) - 3.0 * log_scale[..., None]
        gauss = jnp.logaddexp(jnp.log1p(-data.slip_q) + gauss, jnp.log(data.slip_q) + slip)
    odo = jnp.sum(gauss, -1)
    u, log_sd = innovations(theta, data, variant)
    if variant.noise == "gaussian":
        lik = -0.5 * u * u - 0.5 * _LOG2PI
    else:
        nu = prior.nu
        lik = (math.lgamma(0.5 * (nu + 1)) - math.lgamma(0.5 * nu) - 0.5 * math.log(nu * math.pi)) - 0.5 * (
            nu + 1
        ) * jnp.log1p(u * u / nu)
    lik = jnp.sum(lik - log_sd, -1)
    out = odo + lik + _log_uniform(log_sigma, prior.sigma)
    out = out + _log_uniform(log_tau, prior.tau)
    # a coordinate the variant leaves out keeps its (proper) prior: it integrates to one, the evidence unchanged
    out = out + offset_logprior(b, prior)
    ks = prior.scale_sd / KAPPA_UNIT  # the priors' sds in the stored units
    out = out - 0.5 * (kappa / ks) ** 2 - math.log(ks) - 0.5 * _LOG2PI
    bs = prior.bias_sd * data.rows
    return out - 0.5 * (bias / bs) ** 2 - jnp.log(bs) - 0.5 * _LOG2PI
