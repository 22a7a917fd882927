"""Maximum a posteriori path and map of a robot log (Ch.7): optax L-BFGS (or Adam) on the model's own JAX density.

The variables are the odometry increments in *whitened* units, ``w = (inc - u) / sd``
(so one step size suits radians and metres alike), and the sensors.  The objective
is the exact joint log density (Eq. 7.1) when ``exact=True`` (the default), else the
Rao-Blackwellized path density (Eq. 7.4) with the sensors at their conditional means.
"""
from __future__ import annotations

import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..models import robot as rm

__all__ = ["MAPResult", "map_estimate"]


class MAPResult(NamedTuple):
    increments: np.ndarray  # (T, d)
    poses: np.ndarray  # (T + 1, 3)
    sensors: np.ndarray  # (n, 2 | 3): positions (and orientations for relative pose)
    logdensity: float  # the objective's value at the solution
    n_iterations: int
    grad_norm: float
    runtime_s: float


def _sensor_init(model, inc):
    cond = rm.sensor_conditional(rm.poses_from_increments(inc), model)
    if model.kind == "relative_pose":
        return jnp.concatenate([cond[0], cond[2][:, None]], axis=1)
    return cond[0]


def map_estimate(model: rm.RobotModel, optimizer: str = "lbfgs", max_steps: int = 500, tol: float = 1e-4,
                 exact: bool = True, learning_rate: float = 0.05, init_increments=None) -> MAPResult:
    """Maximise the log density from dead reckoning (or ``init_increments``); stops at ``max_steps`` or when the
    gradient's max-norm in whitened units is below ``tol``."""
    if optimizer not in ("lbfgs", "adam"):
        raise ValueError(f"optimizer must be 'lbfgs' or 'adam', got {optimizer!r}")
    if not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    t0 = time.perf_counter()
    u, sd = model.odometry, model.odometry_sd
    w0 = jnp.zeros_like(u) if init_increments is None else (jnp.asarray(init_increments, u.dtype) - u) / sd

    sunit = model.meas_sd[0]  # sensors in units of the sighting sd: comparable curvature in every coordinate

    def f_rb(params):
        return -rm.rb_logdensity(u + sd * params[0], model)

    def f_joint(params):
        w, v = params
        return -rm.joint_logdensity(u + sd * w, v * sunit, model)

    # the Rao-Blackwellized path density first: far smoother from dead reckoning (the sensors are integrated
    # out); the exact joint is then polished from there (from dead reckoning L-BFGS on the joint stalls)
    (w,), n_it, g = _minimize(f_rb, (w0,), optimizer, max_steps, tol, learning_rate)
    value = -float(f_rb((w,)))
    sensors = _sensor_init(model, u + sd * w)
    if exact:
        (w, v), n2, g = _minimize(f_joint, (w, sensors / sunit), optimizer, max_steps, tol, learning_rate)
        n_it, sensors, value = n_it + n2, v * sunit, -float(f_joint((w, v)))
    inc = u + sd * w
    if not np.isfinite(value):
        raise ValueError("MAP solve diverged (non-finite log density); check the noise model and the data")
    return MAPResult(np.asarray(inc), np.asarray(rm.poses_from_increments(inc)), np.asarray(sensors), value,
                     int(n_it), float(g), time.perf_counter() - t0)


def _minimize(f, params0, optimizer, max_steps, tol, learning_rate):
    """Minimise f from params0 (a tuple of arrays); returns (params, iterations, final gradient max-norm)."""
    opt = optax.lbfgs() if optimizer == "lbfgs" else optax.adam(learning_rate)
    value_and_grad = optax.value_and_grad_from_state(f) if optimizer == "lbfgs" else jax.value_and_grad(f)
    dtype = params0[0].dtype

    def gnorm(g):
        return jnp.max(jnp.stack([jnp.max(jnp.abs(x)) for x in jax.tree_util.tree_leaves(g)]))

    def body(carry):
        params, state, i, _ = carry
        if optimizer == "lbfgs":
            value, grad = value_and_grad(params, state=state)
            updates, state = opt.update(grad, state, params, value=value, grad=grad, value_fn=f)
        else:
            value, grad = value_and_grad(params)
            updates, state = opt.update(grad, state, params)
        return optax.apply_updates(params, updates), state, i + 1, gnorm(grad)

    @jax.jit
    def solve(params):
        carry = (params, opt.init(params), jnp.int32(0), jnp.asarray(jnp.inf, dtype))
        return jax.lax.while_loop(lambda c: (c[2] < max_steps) & (c[3] > tol), body, carry)

    params, _, n_it, g = solve(tuple(params0))
    return params, int(n_it), float(g)
