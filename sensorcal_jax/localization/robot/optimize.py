"""Maximum a posteriori path and map of a robot log (Ch.7): optax L-BFGS (or Adam) on the model's own JAX density.

The variables are the odometry increments in *whitened* units, ``w = (inc - u) / sd``
(so one step size suits radians and metres alike), and the sensors.  The objective
is the exact joint log density (Eq. 7.1) when ``exact=True`` (the default), else the
Rao-Blackwellized path density (Eq. 7.4) with the sensors at their conditional means.
"""

from __future__ import annotations

import time
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ...models import robot as rm

__all__ = ["MAPResult", "map_estimate"]


class MAPResult(NamedTuple):
    increments: np.ndarray  # (T, d)
    poses: np.ndarray  # (T + 1, 3)
    sensors: np.ndarray  # (n, 2 | 3): positions (and orientations for relative pose)
    logdensity: float  # the objective's value at the solution (the joint's when exact, else the path density's)
    n_iterations: int
    grad_norm: float
    runtime_s: float
    polished: bool = False  # the exact joint polish was kept (else the Rao-Blackwellized solution)


def _sensor_init(model, inc):
    cond = rm.sensor_conditional(rm.poses_from_increments(inc), model)
    if model.kind == "relative_pose":
        return jnp.concatenate([cond[0], cond[2][:, None]], axis=1)
    return cond[0]


def map_estimate(
    model: rm.RobotModel,
    optimizer: str = "lbfgs",
    max_steps: int = 2000,
    tol: float = 1e-4,
    exact: bool = True,
    learning_rate: float = 0.05,
    init_increments=None,
) -> MAPResult:
    """Maximise the log density from dead reckoning (or ``init_increments``); stops at ``max_steps`` or when the
    gradient's max-norm in whitened units is below ``tol``."""
    if optimizer not in ("lbfgs", "adam"):
        raise ValueError(f"optimizer must be 'lbfgs' or 'adam', got {optimizer!r}")
    if not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    t0 = time.perf_counter()
    u, sd = model.odometry, model.odometry_sd
    w0 = jnp.zeros_like(u) if init_increments is None else (jnp.asarray(init_increments, u.dtype) - u) / sd

    # the Rao-Blackwellized path density first: far smoother from dead reckoning (the sensors are integrated
    # out); the exact joint is then polished from there (from dead reckoning L-BFGS on the joint stalls).
    # Sensors in units of the sighting sd: comparable curvature in every coordinate.
    (w,), n_it, g = _minimize(_f_rb, (w0,), model, optimizer, max_steps, tol, learning_rate)
    value = -float(_f_rb((w,), model))
    sensors = _sensor_init(model, u + sd * w)
    polished = False
    if exact:  # kept only if it improves the joint density (on range-bearing data L-BFGS can leave for a
        # sensor-on-a-pose singularity of the bearing and diverge; then the RB solution stands)
        sunit = model.meas_sd[0]
        start = -float(_f_joint((w, sensors / sunit), model))
        (w2, v), n2, g2 = _minimize(_f_joint, (w, sensors / sunit), model, optimizer, max_steps, tol, learning_rate)
        polished_value = -float(_f_joint((w2, v), model))
        n_it += n2
        if np.isfinite(polished_value) and polished_value >= start:
            w, sensors, value, g, polished = w2, v * sunit, polished_value, g2, True
        else:
            value = start
    inc = u + sd * w
    if not np.isfinite(value):
        raise ValueError("MAP solve diverged (non-finite log density); check the noise model and the data")
    return MAPResult(
        np.asarray(inc),
        np.asarray(rm.poses_from_increments(inc)),
        np.asarray(sensors),
        value,
        int(n_it),
        float(g),
        time.perf_counter() - t0,
        polished,
    )


def _f_rb(params, model):
    return -rm.rb_logdensity(model.odometry + model.odometry_sd * params[0], model)


def _f_joint(params, model):
    w, v = params
    return -rm.joint_logdensity(model.odometry + model.odometry_sd * w, v * model.meas_sd[0], model)


@partial(jax.jit, static_argnums=(0, 3))
def _solve(f, params0, model, optimizer, max_steps, tol, learning_rate):
    opt = optax.lbfgs() if optimizer == "lbfgs" else optax.adam(learning_rate)
    fm = lambda p: f(p, model)
    value_and_grad = optax.value_and_grad_from_state(fm) if optimizer == "lbfgs" else jax.value_and_grad(fm)

    def gnorm(g):
        return jnp.max(jnp.stack([jnp.max(jnp.abs(x)) for x in jax.tree_util.tree_leaves(g)]))

    def body(carry):
        params, state, i, _ = carry
        if optimizer == "lbfgs":
            value, grad = value_and_grad(params, state=state)
            updates, state = opt.update(grad, state, params, value=value, grad=grad, value_fn=fm)
        else:
            value, grad = value_and_grad(params)
            updates, state = opt.update(grad, state, params)
        return optax.apply_updates(params, updates), state, i + 1, gnorm(grad)

    carry = (params0, opt.init(params0), jnp.int32(0), jnp.asarray(jnp.inf, params0[0].dtype))
    params, _, n_it, g = jax.lax.while_loop(lambda c: (c[2] < max_steps) & (c[3] > tol), body, carry)
    return params, n_it, g


def _minimize(f, params0, model, optimizer, max_steps, tol, learning_rate):
    """Minimise f(params, model) from params0 (a tuple of arrays); returns (params, iterations, final gradient
    max-norm).  The model and ``max_steps`` are arguments of the compiled solver (one program per shape)."""
    params, n_it, g = _solve(
        f, tuple(params0), model, optimizer, jnp.int32(max_steps), jnp.float32(tol), jnp.float32(learning_rate)
    )
    return params, int(n_it), float(g)
