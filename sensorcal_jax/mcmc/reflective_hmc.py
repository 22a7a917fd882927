"""HMC in a whitened displacement with reflecting walls (blackjax's HMC with a velocity Verlet whose position
update bounces off a box): the joint moves of the Ch.6 Laplace stage, the RSS sampler and the range-only robot
sampler.  ``y = y0 + S delta``: the walls are on ``y`` (e.g. a prior box), the dynamics in ``delta`` with an
identity mass matrix; a step that runs out of reflections gets log density -inf (rejected).
:func:`numpy_reflective_drift` is the plain NumPy reference of the drift.
"""

from __future__ import annotations

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
from blackjax.mcmc.integrators import IntegratorState

__all__ = [
    "MAX_REFLECTIONS",
    "reflective_drift",
    "numpy_reflective_drift",
    "reflective_verlet",
    "whitened_hmc",
    "whitened_hmc_moves",
]

MAX_REFLECTIONS = 32


def _hit_times(y, v, lo, hi):
    """Time until each coordinate y + t v meets its wall (inf when it moves along no wall); NumPy or JAX."""
    xp = np if isinstance(y, np.ndarray) else jnp
    up, down = v > 0, v < 0  # the divisions below never see a zero
    t = xp.where(up, (hi - y) / xp.where(up, v, 1.0), xp.where(down, (lo - y) / xp.where(down, v, 1.0), xp.inf))
    return xp.maximum(t, 0.0)


def reflective_drift(S, y0, lo, hi, delta, p, tau, max_reflections: int = MAX_REFLECTIONS):
    """The position half of a leapfrog step in ``delta`` (F,) with momentum p (F,) over time ``tau``, the
    coordinates ``y = y0 + S delta`` (2N,) kept in their box [lo, hi] by reflection: at the first wall a
    straight path meets, p is mirrored in that wall's plane (normal ``S[k]`` in delta-space) and the rest of the
    time runs on.  Returns (delta, p, ok): ok False after ``max_reflections`` (the step is then rejected)."""

    def cond(c):
        return (c[2] > 0) & (c[3] < max_reflections)

    def body(c):
        d, q, left, n = c
        t = _hit_times(y0 + S @ d, S @ q, lo, hi)
        k = jnp.argmin(t)
        hit = t[k] < left
        go = jnp.where(hit, t[k], left)
        d = d + go * q
        a = S[k]
        q = jnp.where(hit, q - 2.0 * (a @ q) / jnp.maximum(a @ a, 1e-30) * a, q)
        return d, q, jnp.where(hit, left - go, 0.0), n + hit.astype(jnp.int32)

    d, q, left, n = jax.lax.while_loop(cond, body, (delta, p, jnp.asarray(tau, delta.dtype), jnp.zeros((), jnp.int32)))
    return d, q, left <= 0


def numpy_reflective_drift(S, y0, lo, hi, delta, p, tau, max_reflections: int = MAX_REFLECTIONS):
    """Plain NumPy reference of :func:`reflective_drift` (float64, a Python loop)."""
    d, q, left = np.array(delta, float), np.array(p, float), float(tau)
    for _ in range(max_reflections):
        t = _hit_times(y0 + S @ d, S @ q, lo, hi)
        k = int(np.argmin(t))
        if t[k] >= left:
            return d + left * q, q, True
        d = d + t[k] * q
        a = S[k]
        q = q - 2.0 * (a @ q) / (a @ a) * a
        left -= t[k]
    return d, q, False


def reflective_verlet(S, y0, lo, hi, max_reflections: int = MAX_REFLECTIONS):
    """A blackjax integrator factory (``integrator(logdensity_fn, kinetic_energy_fn) -> one_step``): velocity
    Verlet with :func:`reflective_drift` as its position update, identity mass matrix in delta.  A step that
    runs out of reflections gets log density -inf (rejected)."""

    def factory(logdensity_fn, kinetic_energy_fn):
        del kinetic_energy_fn  # identity mass matrix: the velocity is the momentum
        value_and_grad = jax.value_and_grad(logdensity_fn)

        def one_step(state, step_size):
            p = state.momentum + 0.5 * step_size * state.logdensity_grad
            d, p, ok = reflective_drift(S, y0, lo, hi, state.position, p, step_size, max_reflections)
            logd, g = value_and_grad(d)
            p = p + 0.5 * step_size * g
            return IntegratorState(d, p, jnp.where(ok, logd, -jnp.inf), g)

        return one_step

    return factory


def whitened_hmc(logdensity_fn, S, y0, lo, hi, step_size, n_steps: int, dtype=jnp.float32):
    """blackjax HMC in the whitened displacement delta of ``y = y0 + S delta`` (S (D, F)): identity mass matrix in
    delta, trajectories reflected at the walls [lo, hi] of y (:func:`reflective_verlet`); ``logdensity_fn(delta)``.
    """
    return blackjax.hmc(
        logdensity_fn,
        step_size=step_size,
        inverse_mass_matrix=jnp.ones(S.shape[1], dtype),
        num_integration_steps=n_steps,
        integrator=reflective_verlet(S, y0, lo, hi),
    )


def whitened_hmc_moves(key, logdensity_fn, S, y0, lo, hi, step_size, n_steps: int, n_moves: int, dtype=jnp.float32):
    """``n_moves`` :func:`whitened_hmc` moves of one chain from ``delta = 0``: (final delta, its log density, the
    number accepted).  The caller maps ``y0 + S delta`` back to its position (and vmaps over chains)."""
    hmc = whitened_hmc(logdensity_fn, S, y0, lo, hi, step_size, n_steps, dtype)
    st = hmc.init(jnp.zeros(S.shape[1], dtype))

    def move(carry, k):
        st, acc = carry
        st, info = hmc.step(k, st)
        return (st, acc + info.is_accepted.astype(jnp.int32)), None

    (st, acc), _ = jax.lax.scan(move, (st, jnp.int32(0)), jax.random.split(key, n_moves))
    return st.position, st.logdensity, acc
