"""Slip-aware odometry (Ch.7 on real robots): each step's noise mostly nominal, occasionally large.

Real odometry goes wrong in *events*: a wheel slips on a smooth patch, the robot is pushed, a motor
stalls while its velocity command keeps being integrated.  Between events the dead reckoning is as good
as its nominal noise says; during one it is off by many sds.  A white Gaussian model (Table 7.1) cannot
hold both, so the posterior trusts the bad steps; a larger sd everywhere (tried on MRCLAM, see
docs/results_ch7.md) wastes the good ones.

Model, per step t and per odometry component j (rotation, translation[, rotation2]), in units of the
nominal sd ``s_tj`` (``NoiseModel.odometry_sd``): the standardized residual ``r_tj = (inc_tj - u_tj) / s_tj``
is drawn from the two-component scale mixture

    r_tj ~ (1 - p) N(0, 1) + p N(0, k^2),

independently over steps and components, the component marginalised in closed form (a log-sum-exp of
two Gaussians per residual).  ``p = NoiseModel.odo_slip_p`` is the rate of slip events (0: the white
model exactly), ``k = odo_slip_k`` their size in nominal sds (documented default 5: an event is a
residual of several sds, which the nominal component puts at odds of 1e-5 or less).  The noise is still a
function of the *measured* odometry only, so given the path the sightings are untouched: the
Rao-Blackwellization of the sensors (``models.robot.rb_logmarginal``) applies unchanged, only the
odometry term of the path density changes.

Why a scale mixture and not Student-t increments: the data's story is events, and the mixture says so
with two numbers one can read (how often, how large), and keeps the nominal steps' curvature exactly the
white model's (a Student-t with a small nu is sharper than N(0, 1) at its centre, so it would tighten the
ordinary steps while it widens the tails).  The posterior probability that step t's component j was a slip,
``slip_responsibility``, says which steps the model treats as events (the oracle study reads it).

The Laplace evidence of a mixture is approximate: the log density is not quadratic (its curvature falls
from 1 to 1/k^2 across the crossover at a few sds, and is negative in between), and the Gaussian at the
mode ignores the mass a step has under the other component.  ``localization.robot.laplace`` holds an
importance-sampling estimate that a test compares it with on a small simulated log.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

__all__ = ["DEFAULT_SLIP_K", "slip_constants", "slip_logdensity", "slip_responsibility"]

DEFAULT_SLIP_K = 5.0  # an event's sd in nominal sds when none is given (NoiseModel.odo_slip_k)
_LOG2PI = math.log(2.0 * math.pi)


def slip_constants(p: float, k: float) -> np.ndarray:
    """(4,) float64: log(1 - p), log p - log k, 1 / k^2 and k; what :func:`slip_logdensity` takes (a data leaf of
    the model, so one compiled program serves every (p, k))."""
    if not (0.0 < p < 1.0 and k >= 1.0):
        raise ValueError(f"slip mixture needs 0 < p < 1 and k >= 1, got p={p!r}, k={k!r}")
    return np.array([math.log1p(-p), math.log(p) - math.log(k), 1.0 / (k * k), k])


def _branches(r, c):
    c = c.reshape((4,) + (1,) * r.ndim)
    half = 0.5 * r * r
    return c[0] - half, c[1] - half * c[2]


def slip_logdensity(r, constants):
    """sum over steps and components of log[(1 - p) N(r; 0, 1) + p N(r; 0, k^2)], (*chains,).

    r: (T, d, *chains) standardized residuals; constants: (4,) from :func:`slip_constants`."""
    a, b = _branches(r, constants)
    return jnp.sum(jnp.logaddexp(a, b) - 0.5 * _LOG2PI, axis=(0, 1))


def slip_responsibility(r, constants):
    """(T, d, *chains): the posterior probability of the slip component for each standardized residual."""
    a, b = _branches(r, constants)
    return jnp.exp(b - jnp.logaddexp(a, b))
