"""Plain NumPy reference of one step of the Ch.7 default sampler kernel (:mod:`sensorcal_jax.localization.robot`).

The default kernel (``RobotSettings()``: ``blocking=True, rao_blackwell=True, block_moves=10``) is, per
step and per restart (chain),

1. a single-site sweep over the ``T`` *whitened odometry increments* ``w_t = (inc_t - u_t) / sd_t`` (the path;
   the sensors are integrated out), visiting every site once in a given order (``order="shuffle"`` draws the
   order): site ``s`` proposes ``w_s + scale_s * eps`` (all ``d`` coordinates: the coordinate mask of the
   blocked, Rao-Blackwellized target is all ones) and is accepted when ``log_u < log p(w') - log p(w)``
   (a NaN difference rejects), ``log p`` the Rao-Blackwellized path density (Eq. 7.4);
2. then ``n_moves`` whole-path moves ``w' = w + scale_block * (S @ eps)`` with a given square root ``S`` of a
   proposal covariance over the flattened ``T * d`` coordinates (``mcmc.block.block_rw_step``), accepted by
   the same rule.

The densities are the loop references of :mod:`sensorcal_jax.models.robot_reference` (float64), evaluated
chain by chain.  Every random number is an argument: ``order`` (n_steps,), ``eps`` (n_steps, d, C), ``log_u``
(n_steps, C); block ``eps`` (n_moves, T * d, C) and ``log_u`` (n_moves, C) — the arrays
``mcmc.single_site.sweep_randomness`` and ``mcmc.block.block_noise`` draw, so a JAX step can be replayed
exactly (``tests/test_robot_sampler_reference.py``); :func:`draw_randomness` draws them with NumPy for timing.

``log`` is anything with ``odometry, step, sensor, z, kind, n_sensors`` (an ``io.robot.RobotLog`` or a
``models.robot_reference.RefData``); ``noise`` a ``models.robot.NoiseModel``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ...models import robot_reference as ref

__all__ = ["KernelRandomness", "logdensity", "sweep", "block_moves", "kernel_step", "draw_randomness"]


class KernelRandomness(NamedTuple):
    order: np.ndarray  # (n_steps,) site visited at each step of the sweep
    eps: np.ndarray  # (n_steps, d, C) standard normal
    log_u: np.ndarray  # (n_steps, C) log U(0, 1)
    block_eps: np.ndarray | None = None  # (n_moves, T * d, C)
    block_log_u: np.ndarray | None = None  # (n_moves, C)


def _check_w(w, log):
    w = np.array(w, dtype=float)  # a copy: the caller's array is never modified
    T, d = np.shape(log.odometry)
    if w.ndim != 3 or w.shape[:2] != (T, d):
        raise ValueError(f"w must have shape (T, d, chains) = ({T}, {d}, C), got {w.shape}")
    return w


def logdensity(w, log, noise) -> np.ndarray:
    """Rao-Blackwellized path log density (Eq. 7.4) at whitened increments ``w`` (T, d, *c), chain by chain."""
    u = np.asarray(log.odometry, float)
    sd = ref.odometry_sd(u, noise)
    w = np.asarray(w, float)
    inc = u.reshape(u.shape + (1,) * (w.ndim - 2)) + sd.reshape(sd.shape + (1,) * (w.ndim - 2)) * w
    return ref.rb_logdensity(inc, log, noise)


def _accept(log_u, new_logd, logd):
    delta = new_logd - logd
    return bool(log_u < (-math.inf if math.isnan(delta) else delta))


def sweep(w, logd, log, noise, scales, order, eps, log_u):
    """One single-site sweep; returns (w, logd, accepted (n_steps, C) bool).

    w: (T, d, C) whitened increments; logd: (C,) their log density (None: computed); scales: (T,) or (T, C)
    per-site proposal scale; order: (n_steps,) sites; eps: (n_steps, d, C); log_u: (n_steps, C)."""
    w = _check_w(w, log)
    T, d, C = w.shape
    order = np.asarray(order, int)
    eps, log_u = np.asarray(eps, float), np.asarray(log_u, float)
    if eps.shape != (order.size, d, C) or log_u.shape != (order.size, C):
        raise ValueError(
            f"eps must have shape ({order.size}, {d}, {C}) and log_u ({order.size}, {C}); "
            f"got {eps.shape} and {log_u.shape}"
        )
    if order.size and (order.min() < 0 or order.max() >= T):
        raise ValueError(f"order holds sites outside [0, {T}): {order.tolist()}")
    sc = np.broadcast_to(np.asarray(scales, float).reshape(T, -1), (T, C))
    logd = logdensity(w, log, noise) if logd is None else np.array(logd, dtype=float)
    accepted = np.zeros((order.size, C), bool)
    for j, s in enumerate(order):
        for c in range(C):
            prop = w[:, :, c].copy()
            prop[s] = prop[s] + sc[s, c] * eps[j, :, c]
            new = float(logdensity(prop, log, noise))
            if _accept(log_u[j, c], new, logd[c]):
                w[:, :, c], logd[c], accepted[j, c] = prop, new, True
    return w, logd, accepted


def block_moves(w, logd, log, noise, sqrt_cov, scale, eps, log_u):
    """``n_moves`` whole-path moves ``w + scale * (S @ eps)``; returns (w, logd, accepted (n_moves, C) bool).

    sqrt_cov: (T * d, T * d); eps: (n_moves, T * d, C); log_u: (n_moves, C)."""
    w = _check_w(w, log)
    T, d, C = w.shape
    P = T * d
    S = np.asarray(sqrt_cov, float)
    eps, log_u = np.asarray(eps, float), np.asarray(log_u, float)
    if S.shape != (P, P):
        raise ValueError(f"sqrt_cov must have shape ({P}, {P}), got {S.shape}")
    if eps.ndim != 3 or eps.shape[1:] != (P, C) or log_u.shape != (eps.shape[0], C):
        raise ValueError(
            f"eps must have shape (n_moves, {P}, {C}) and log_u (n_moves, {C}); got {eps.shape} and {log_u.shape}"
        )
    logd = logdensity(w, log, noise) if logd is None else np.array(logd, dtype=float)
    accepted = np.zeros((eps.shape[0], C), bool)
    for j in range(eps.shape[0]):
        for c in range(C):
            prop = w[:, :, c] + float(scale) * (S @ eps[j, :, c]).reshape(T, d)
            new = float(logdensity(prop, log, noise))
            if _accept(log_u[j, c], new, logd[c]):
                w[:, :, c], logd[c], accepted[j, c] = prop, new, True
    return w, logd, accepted


def kernel_step(w, logd, log, noise, scales, rnd: KernelRandomness, sqrt_cov=None):
    """The sampler's kernel: a sweep with ``scales[:T]``, then (when ``sqrt_cov`` is given) the block moves with
    ``scales[T]`` (``mcmc.block.sweep_then_block``'s layout).  Returns (w, logd, site accepted (n_steps, C),
    block accepted (n_moves, C) or None)."""
    T = np.shape(log.odometry)[0]
    scales = np.asarray(scales, float)
    w, logd, acc = sweep(w, logd, log, noise, scales[:T], rnd.order, rnd.eps, rnd.log_u)
    if sqrt_cov is None:
        return w, logd, acc, None
    if scales.shape[0] != T + 1 or rnd.block_eps is None:
        raise ValueError("the block moves need scales of length T + 1 (the last the block scale) and block noise")
    w, logd, bacc = block_moves(w, logd, log, noise, sqrt_cov, scales[T], rnd.block_eps, rnd.block_log_u)
    return w, logd, acc, bacc


def draw_randomness(rng: np.random.Generator, T: int, d: int, C: int, n_moves: int = 0) -> KernelRandomness:
    """One step's random numbers from a NumPy generator (a shuffled order of the T sites, as ``order="shuffle"``)."""
    lu = lambda *shape: np.log(rng.uniform(1e-38, 1.0, size=shape))
    blk = (rng.standard_normal((n_moves, T * d, C)), lu(n_moves, C)) if n_moves else (None, None)
    return KernelRandomness(rng.permutation(T), rng.standard_normal((T, d, C)), lu(T, C), *blk)
