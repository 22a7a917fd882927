"""Rao-Blackwellized particle filter (FastSLAM) for robot-assisted network localization (thesis Ch.7 §5.1).

Each of the K particles carries a pose and, for every sensor, a Gaussian (mean, covariance) over its
position ``(x, y)`` (``range_bearing``) or pose ``(x, y, phi)`` (``relative_pose``); particles are a
leading axis of every array and ``lax.scan`` runs over the steps ``t = 0..T`` (step 0: the sightings
at pose 0, no motion; see :mod:`.ekf` for the step layout and the shared geometry).  Per step:

1. propose pose ``t`` from pose ``t - 1``, in the whitened increment ``v`` (increment ``= u_t + sd_t * v``,
   prior ``v ~ N(0, I)`` = the odometry model):

   * ``"motion"`` (the thesis' 'basic' variant): ``v ~ N(0, I)``, importance factor 1;
   * ``"linearized"`` (FastSLAM 2.0 style): the motion and the readings of the step's sightings of
     sensors seen before the step are linearized at the odometry's pose ``f(s_{t-1}, u_t)`` and the
     particle's sensor means, giving the Gaussian ``q(v) = N(mu_v, Sigma_v)``,
     ``Sigma_v = (I + sum_k Hv_k^T Z_k^-1 Hv_k)^-1``, ``mu_v = Sigma_v sum_k Hv_k^T Z_k^-1 nu_k`` with
     ``Hv = (d h / d pose)(d f / d increment) diag(sd)`` and ``Z = Hm Sigma_j Hm^T + R``; the importance
     factor is ``N(v; 0, I) / q(v)``.  ``linearize_iters > 1`` relinearizes at ``mu_v`` (Gauss-Newton:
     ``mu_v = Sigma_v sum_k Hv_k^T Z_k^-1 (nu_k + Hv_k v_lin)``), which matters at close range, where a
     range-bearing reading is far from linear in the pose (the importance factor stays exact either way);

2. take the step's sightings one after another: a sensor seen for the first time gets the Gaussian of
   the inverted reading (``Jz R Jz^T``; under the flat sensor prior this contributes the same factor to
   every particle, left out), a seen one an EKF update whose predictive density
   ``N(nu; 0, Hm Sigma_j Hm^T + R)`` multiplies the weight;
3. normalize the weights, record the ESS and the weighted-mean sensor positions, and resample
   (``"systematic"`` or ``"multinomial"``) when ``ESS < ess_threshold * K``.

Random numbers: step ``t`` draws a standard normal ``(K, d + 1)`` from ``fold_in(key, t)``: the first
``d`` columns drive the proposal, the normal CDF of the last column gives the resampling uniform(s)
(``()`` systematic: row 0, ``(K,)`` multinomial); :func:`rbpf_draws` returns the same numbers (for the
NumPy reference in :mod:`.filters_reference`).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ...io.robot import RobotLog
from ...models.robot import NoiseModel, wrap
from .ekf import (
    FilterArrays,
    _chol_small,
    _gauss_logpdf,
    _innovation,
    _inv_small,
    _inverse,
    _meas_cov,
    _meas_jac,
    _mm,
    _motion,
    _motion_jac,
    _mv,
    _predict,
    _t,
    filter_arrays,
)
from .metrics import gaussian_draws

__all__ = ["PROPOSALS", "RESAMPLERS", "RBPFResult", "rbpf_localize", "rbpf_draws", "systematic_indices"]

PROPOSALS = ("motion", "linearized")
RESAMPLERS = ("systematic", "multinomial")


def _step_draws(key, t, n_particles, d, resample, dtype):
    """One normal draw (K, d + 1) from ``fold_in(key, t)``: the proposal's (K, d), and the resampling
    uniform(s) as the normal CDF of the last column (row 0 for systematic; one threefry call compiles faster)."""
    g = jax.random.normal(jax.random.fold_in(key, t), (n_particles, d + 1), dtype)
    u = jax.scipy.special.ndtr(g[0, d] if resample == "systematic" else g[:, d])
    return g[:, :d], jnp.minimum(u, 1.0 - jnp.finfo(dtype).epsneg)


_step_draws_jit = jax.jit(_step_draws, static_argnums=(2, 3, 4, 5))


def _as_key(seed):
    if isinstance(seed, (bool, np.bool_)):
        raise ValueError(f"seed must be an integer or a JAX PRNG key, got {seed!r}")
    if isinstance(seed, numbers.Integral):
        return jax.random.PRNGKey(int(seed))
    return seed


def rbpf_draws(seed, n_particles: int, n_steps: int, d: int, resample: str = "systematic", dtype=None):
    """The filter's random numbers for a log of ``n_steps`` motions: normals (T + 1, K, d) and uniforms
    (T + 1,) (systematic) or (T + 1, K) (multinomial), as NumPy arrays."""
    key = _as_key(seed)
    dtype = jax.dtypes.canonicalize_dtype(jnp.float64) if dtype is None else dtype
    draws = [_step_draws_jit(key, jnp.int32(t), n_particles, d, resample, dtype) for t in range(n_steps + 1)]
    return np.stack([np.asarray(e) for e, _ in draws]), np.stack([np.asarray(u) for _, u in draws])


def _searchsorted_clip(cdf, pos):
    return jnp.minimum(jnp.searchsorted(cdf, pos * cdf[-1], side="right"), cdf.shape[0] - 1).astype(jnp.int32)


def systematic_indices(w, u, n: int):
    """Systematic resampling: n ancestor indices for normalized weights w (K,) and one uniform u in [0, 1)."""
    return _searchsorted_clip(jnp.cumsum(w), (jnp.arange(n, dtype=w.dtype) + u) / n)


class _Carry(NamedTuple):
    poses: jax.Array  # (K, 3)
    mu: jax.Array  # (K, n, q)
    sig: jax.Array  # (K, n, q, q)
    seen: jax.Array  # (n,)
    logw: jax.Array  # (K,) normalized
    log_path: jax.Array  # (K,)
    log_evidence: jax.Array  # ()


def _proposal(arrays, R, c, t, eps, u, sd, n_iter):
    """Linearized-evidence proposal: draws v (K, d) and log N(v; 0, I) - log q(v) (K,).

    The readings are linearized at the increment ``u + sd * v_lin``: first ``v_lin = 0`` (the odometry's
    pose), then (``n_iter > 1``, traced) at the previous Gaussian's mean, Gauss-Newton style."""
    kind, d = arrays.kind, u.shape[-1]
    K = c.poses.shape[0]
    eye = jnp.eye(d, dtype=eps.dtype)
    xs = (arrays.slot_sensor[t], arrays.slot_z[t], arrays.slot_valid[t])

    def linearize(v_lin):
        inc = u + sd * v_lin
        s_lin = _motion(c.poses, inc)
        _, G = _motion_jac(c.poses, inc)
        Gv = G * sd

        def slot(acc, x):
            j, zr, valid = x
            mu_j, s_j = c.mu[:, j], c.sig[:, j]
            Hs, Hm = _meas_jac(kind, s_lin, mu_j)
            Zi, _ = _inv_small(_mm(_mm(Hm, s_j), _t(Hm)) + R)
            Hv = _mm(Hs, Gv)
            HtZi = _mm(_t(Hv), Zi)
            nu = _innovation(kind, zr, _predict(kind, s_lin, mu_j))
            use = (valid & c.seen[j]).astype(eps.dtype)
            return (acc[0] + use * _mm(HtZi, Hv), acc[1] + use * _mv(HtZi, nu)), None

        zero = (jnp.zeros((K, d, d), eps.dtype), jnp.zeros((K, d), eps.dtype))
        (A, b), _ = lax.scan(slot, zero, xs)
        Sv, _ = _inv_small(eye + A)
        return _mv(Sv, b + _mv(A, v_lin)), Sv

    init = (jnp.zeros((K, d), eps.dtype), jnp.broadcast_to(eye, (K, d, d)))
    mean, Sv = lax.fori_loop(0, n_iter, lambda i, ms: linearize(ms[0]), init)
    L = _chol_small(Sv)
    v = mean + _mv(L, eps)
    logdiag = jnp.sum(jnp.log(jnp.diagonal(L, axis1=-2, axis2=-1)), -1)
    return v, -0.5 * jnp.sum(v * v, -1) + 0.5 * jnp.sum(eps * eps, -1) + logdiag


def _sightings(arrays, R, poses, mu, sig, seen, t):
    """The step's sightings in order: new sensors initialized, seen ones updated; log-likelihood (K,)."""
    kind, K = arrays.kind, poses.shape[0]

    def slot(carry, x):
        mu, sig, seen, ll = carry
        j, zr, valid = x
        zr = jnp.broadcast_to(zr, (K, zr.shape[-1]))
        m0, _, Jz = _inverse(kind, poses, zr)
        s0 = _mm(_mm(Jz, R), _t(Jz))
        mu_j, s_j = mu[:, j], sig[:, j]
        _, Hm = _meas_jac(kind, poses, mu_j)
        HmT = _t(Hm)
        Zi, det = _inv_small(_mm(_mm(Hm, s_j), HmT) + R)
        Kg = _mm(_mm(s_j, HmT), Zi)
        nu = _innovation(kind, zr, _predict(kind, poses, mu_j))
        mu_u = mu_j + _mv(Kg, nu)
        if mu_u.shape[-1] == 3:
            mu_u = mu_u.at[:, 2].set(wrap(mu_u[:, 2]))
        IKH = jnp.eye(mu_j.shape[-1], dtype=mu.dtype) - _mm(Kg, Hm)
        s_u = _mm(_mm(IKH, s_j), _t(IKH)) + _mm(_mm(Kg, R), _t(Kg))
        s_u = 0.5 * (s_u + _t(s_u))
        is_init, is_upd = valid & ~seen[j], valid & seen[j]
        mu = mu.at[:, j].set(jnp.where(is_init, m0, jnp.where(is_upd, mu_u, mu_j)))
        sig = sig.at[:, j].set(jnp.where(is_init, s0, jnp.where(is_upd, s_u, s_j)))
        ll = ll + jnp.where(is_upd, _gauss_logpdf(nu, Zi, det), 0.0)
        return (mu, sig, seen.at[j].set(seen[j] | valid), ll), None

    init = (mu, sig, seen, jnp.zeros(K, mu.dtype))
    (mu, sig, seen, ll), _ = lax.scan(slot, init, (arrays.slot_sensor[t], arrays.slot_z[t], arrays.slot_valid[t]))
    return mu, sig, seen, ll


@partial(jax.jit, static_argnames=("n_particles", "proposal", "resample", "keep_paths"))
def _rbpf_run(arrays: FilterArrays, key, ess_threshold, n_iter, n_particles, proposal, resample, keep_paths):
    K, n, q = n_particles, arrays.n_sensors, arrays.q
    dt = arrays.odometry.dtype
    d = arrays.odometry.shape[1]
    R = _meas_cov(arrays.kind, arrays.meas_sd)
    c0 = _Carry(
        jnp.zeros((K, 3), dt),
        jnp.zeros((K, n, q), dt),
        jnp.zeros((K, n, q, q), dt),
        jnp.zeros(n, bool),
        jnp.full(K, -math.log(K), dt),
        jnp.zeros(K, dt),
        jnp.zeros((), dt),
    )

    def step(c, t):
        eps, uni = _step_draws(key, t, K, d, resample, dt)
        u, sd = arrays.odometry[t], arrays.odometry_sd[t]
        if proposal == "motion":
            v, log_ratio = eps, jnp.zeros(K, dt)
        else:
            v, log_ratio = _proposal(arrays, R, c, t, eps, u, sd, n_iter)
        poses = _motion(c.poses, u + sd * v)
        mu, sig, seen, ll = _sightings(arrays, R, poses, c.mu, c.sig, c.seen, t)
        lw = c.logw + ll + log_ratio
        lw = jnp.where(jnp.isnan(lw), -jnp.inf, lw)
        lse = jax.nn.logsumexp(lw)
        lw = lw - lse
        w = jnp.exp(lw)
        ess = 1.0 / jnp.sum(w * w)
        mean = jnp.sum(w[:, None, None] * mu[:, :, :2], 0)
        log_path = c.log_path + ll + jnp.where(t > 0, -0.5 * jnp.sum(v * v, -1), 0.0)
        do = ess < ess_threshold * K

        def gather(_):
            if resample == "systematic":
                idx = systematic_indices(w, uni, K)
            else:
                idx = _searchsorted_clip(jnp.cumsum(w), uni)
            return idx, (poses[idx], mu[idx], sig[idx], log_path[idx], jnp.full(K, -math.log(K), dt))

        def keep(_):
            return jnp.arange(K, dtype=jnp.int32), (poses, mu, sig, log_path, lw)

        idx, (poses_r, mu_r, sig_r, lp_r, lw_r) = lax.cond(do, gather, keep, None)
        new = _Carry(poses_r, mu_r, sig_r, seen, lw_r, lp_r, c.log_evidence + lse)
        rec = (ess, do, mean, seen, lse) + ((poses, idx) if keep_paths else ())
        return new, rec

    return lax.scan(step, c0, jnp.arange(arrays.n_steps + 1))


@dataclass(frozen=True)
class RBPFResult:
    """The particles after the last step (NumPy arrays) and the per-step record.

    log_weights: normalized (logsumexp 0); after a resampling at the last step all equal ``-log K``.
    ess (T + 1,): the ESS after weighting at each step (before its resampling); resampled (T + 1,) bool.
    mean_history (T + 1, n, 2): the weighted mean of the particles' sensor means at each step (before its
    resampling; zeros for sensors not yet seen, see ``seen_history``).
    log_evidence: the filter's estimate of log p(z | u) up to the constant of the new-sensor sightings.
    log_path (K,): each particle's log p(path | u) + log p(z | path) (its sightings' predictive densities),
    up to a constant shared by every particle (the odometry normalizer and the new-sensor sightings).
    pose_history (T + 1, K, 3) and ancestors (T + 1, K): the proposed poses at each step and the
    resampling's ancestor indices (``keep_paths=True``), for :meth:`paths`."""

    poses: np.ndarray  # (K, 3)
    sensor_mean: np.ndarray  # (K, n, 2)
    sensor_cov: np.ndarray  # (K, n, 2, 2)
    orientation_mean: np.ndarray | None  # (K, n) relative_pose only
    orientation_var: np.ndarray | None  # (K, n)
    log_weights: np.ndarray  # (K,)
    ess: np.ndarray  # (T + 1,)
    resampled: np.ndarray  # (T + 1,)
    mean_history: np.ndarray  # (T + 1, n, 2)
    seen_history: np.ndarray  # (T + 1, n)
    log_evidence: float
    log_evidence_steps: np.ndarray  # (T + 1,) the step's increments of log_evidence
    log_path: np.ndarray  # (K,)
    pose_history: np.ndarray | None
    ancestors: np.ndarray | None
    kind: str
    proposal: str

    def __repr__(self) -> str:
        K, n = self.sensor_mean.shape[:2]
        return (
            f"RBPFResult({K} particles, {n} sensors, {self.ess.shape[0] - 1} steps, "
            f"{int(np.sum(self.resampled))} resamplings)"
        )

    @property
    def weights(self) -> np.ndarray:
        w = np.exp(self.log_weights - np.max(self.log_weights))
        return w / w.sum()

    def weighted_mean(self) -> np.ndarray:
        """(n, 2) mixture mean of the sensor positions."""
        return np.einsum("k,kij->ij", self.weights, self.sensor_mean)

    def weighted_cov(self) -> np.ndarray:
        """(n, 2, 2) mixture covariance: sum_k w_k (Sigma_k + (mu_k - mu)(mu_k - mu)^T)."""
        w, mu = self.weights, self.sensor_mean
        r = mu - self.weighted_mean()
        return np.einsum("k,knij->nij", w, self.sensor_cov) + np.einsum("k,kni,knj->nij", w, r, r)

    def sample_sensors(self, key, n: int | None = None) -> np.ndarray:
        """n sensor maps (n, n_sensors, 2) (default K): particles drawn by systematic resampling on the
        weights, then each one's sensor positions drawn from its Gaussians (the thesis' final step).
        ``key``: an integer seed (``numpy.random.default_rng``) or a JAX PRNG key."""
        n = self.log_weights.shape[0] if n is None else n
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        n = int(n)
        shape = (n,) + self.sensor_mean.shape[1:]
        if isinstance(key, (bool, np.bool_)):
            raise ValueError(f"key must be an integer seed or a JAX PRNG key, got {key!r}")
        if isinstance(key, numbers.Integral):
            rng = np.random.default_rng(int(key))
            u, eps = rng.uniform(), rng.standard_normal(shape)
        else:
            k1, k2 = jax.random.split(key)
            u, eps = float(jax.random.uniform(k1)), np.asarray(jax.random.normal(k2, shape), float)
        c = np.cumsum(self.weights)
        idx = np.minimum(np.searchsorted(c, (np.arange(n) + u) / n * c[-1], side="right"), len(c) - 1)
        return gaussian_draws(self.sensor_mean[idx], self.sensor_cov[idx], eps)

    def paths(self) -> np.ndarray:
        """(K, T + 1, 3) every final particle's path, traced back through the resampling ancestors."""
        if self.pose_history is None:
            raise ValueError("paths: the filter was run with keep_paths=False")
        T1, K = self.ancestors.shape
        out = np.empty((K, T1, 3), self.pose_history.dtype)
        idx = np.arange(K)
        for t in range(T1 - 1, -1, -1):
            idx = self.ancestors[t][idx]
            out[:, t] = self.pose_history[t][idx]
        return out

    @property
    def best_particle(self) -> int:
        """Index of the particle with the highest ``log_path`` (the filter's maximum-likelihood sample)."""
        return int(np.argmax(self.log_path))


def rbpf_localize(
    log: RobotLog,
    n_particles: int = 1000,
    noise: NoiseModel | None = None,
    proposal: str = "motion",
    seed=0,
    resample: str = "systematic",
    ess_threshold: float = 0.5,
    keep_paths: bool = True,
    linearize_iters: int = 1,
) -> RBPFResult:
    """FastSLAM over a whole log (``noise`` defaults to ``log.noise``; ``seed`` an integer or a JAX key).

    ``linearize_iters`` (``proposal="linearized"`` only): how many times the proposal is linearized, first
    at the odometry's pose, then at the previous proposal mean (1: the thesis' / FastSLAM 2.0 proposal)."""
    if isinstance(n_particles, bool) or not isinstance(n_particles, (int, np.integer)) or n_particles < 1:
        raise ValueError(f"n_particles must be a positive integer, got {n_particles!r}")
    if proposal not in PROPOSALS:
        raise ValueError(f"proposal must be one of {PROPOSALS}, got {proposal!r}")
    if resample not in RESAMPLERS:
        raise ValueError(f"resample must be one of {RESAMPLERS}, got {resample!r}")
    if (
        isinstance(ess_threshold, bool)
        or not isinstance(ess_threshold, numbers.Real)
        or not 0.0 <= float(ess_threshold) <= 1.0
    ):
        raise ValueError(f"ess_threshold must be a number in [0, 1], got {ess_threshold!r}")
    if isinstance(linearize_iters, bool) or not isinstance(linearize_iters, (int, np.integer)) or linearize_iters < 1:
        raise ValueError(f"linearize_iters must be a positive integer, got {linearize_iters!r}")
    arrays = filter_arrays(log, noise)
    key = _as_key(seed)
    c, rec = _rbpf_run(
        arrays,
        key,
        jnp.asarray(ess_threshold, arrays.odometry.dtype),
        jnp.int32(linearize_iters),
        int(n_particles),
        proposal,
        resample,
        bool(keep_paths),
    )
    a = lambda x: np.asarray(x)
    mu, sig = a(c.mu), a(c.sig)
    rp = log.kind == "relative_pose"
    return RBPFResult(
        a(c.poses),
        mu[:, :, :2],
        sig[:, :, :2, :2],
        mu[:, :, 2] if rp else None,
        sig[:, :, 2, 2] if rp else None,
        a(c.logw),
        a(rec[0]),
        a(rec[1]),
        a(rec[2]),
        a(rec[3]),
        float(c.log_evidence),
        a(rec[4]),
        a(c.log_path),
        a(rec[5]) if keep_paths else None,
        a(rec[6]) if keep_paths else None,
        log.kind,
        proposal,
    )
