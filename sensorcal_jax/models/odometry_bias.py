"""A slowly varying odometry bias (Ch.7 on real robots): the odometry noise as white noise plus an AR(1) series.

Table 7.1's odometry noise is independent from step to step.  A real robot's is not: a wheel that
slips on one stretch of floor, a motor that lags its velocity command while the robot is slow, a
turn-rate gain that drifts with the battery, all bias many consecutive steps the same way.  White
noise averages such an error out along the path, so the posterior becomes confident and wrong
(MRCLAM Dataset 1: with the landmarks held at their surveyed positions, the odometry of 20-step
stretches is off by factors 0.4-1.5 in translation and by up to 0.5 rad in heading, while each
step's error is within 3.5 of its sd).

Model, per odometry component j (rotation, translation[, rotation2]), in units of each step's sd
``s_tj`` (``NoiseModel.odometry_sd``): the standardized residual ``r_tj = (inc_tj - u_tj) / s_tj`` is

    r_tj = b_tj + e_tj,   e_tj ~ N(0, 1) independent,
    b_1j ~ N(0, sigma^2),  b_tj = rho b_(t-1)j + N(0, sigma^2 (1 - rho^2))   (stationary AR(1)),

so ``r_.j ~ N(0, I + sigma^2 rho^|i - k|)``; the components are independent of each other.
``sigma = NoiseModel.odo_bias_sd`` (0: the white model exactly), ``rho = odo_bias_corr`` (a bias
lasting about ``1 / (1 - rho)`` steps; rho -> 1 is a constant scale error of the odometry).

The log density is the Kalman filter's prediction-error decomposition of that series.  Its gains and
innovation variances depend only on (T, sigma, rho), so :func:`filter_constants` computes them once
(NumPy, at ``models.robot.prepare``); what is left per evaluation is a linear recursion of the
filtered mean, ``m_t = rho (1 - K_t) m_(t-1) + K_t r_t``, run as an associative scan (log T depth,
vectorized over components and chains).  ``models.robot_reference`` holds the dense-covariance
reference the tests compare it with.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["filter_constants", "ar_logdensity"]

_LOG2PI = math.log(2.0 * math.pi)


def filter_constants(n_steps: int, sigma: float, rho: float) -> np.ndarray:
    """(T, 3) float64: innovation variance S_t, Kalman gain K_t and rho, for r_t = b_t + e_t (module docstring)."""
    out = np.empty((int(n_steps), 3))
    p_pred = sigma * sigma
    q = sigma * sigma * (1.0 - rho * rho)
    for t in range(int(n_steps)):
        S = p_pred + 1.0
        K = p_pred / S
        out[t] = S, K, rho
        p_pred = rho * rho * (1.0 - K) * p_pred + q
    return out


def ar_logdensity(r, constants):
    """sum over steps and components of the series' log density, (*chains,).

    r: (T, d, *chains) standardized residuals; constants: (T, 3) from :func:`filter_constants`."""
    S, K, rho = (constants[:, i].reshape((-1,) + (1,) * (r.ndim - 1)) for i in range(3))
    a = jnp.broadcast_to(rho * (1.0 - K), r.shape)
    b = K * r

    def combine(x, y):  # (a_x, b_x) then (a_y, b_y): m -> a_y (a_x m + b_x) + b_y
        return y[0] * x[0], y[0] * x[1] + y[1]

    _, m = jax.lax.associative_scan(combine, (a, b), axis=0)  # filtered means (from m_0 = 0)
    pred = rho * jnp.concatenate([jnp.zeros_like(m[:1]), m[:-1]], axis=0)
    v = r - pred
    return jnp.sum(-0.5 * (v * v / S + jnp.log(S) + _LOG2PI), axis=(0, 1))
