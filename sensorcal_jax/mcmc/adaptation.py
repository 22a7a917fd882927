"""Automatic proposal-scale tuning (thesis Ch.7 §3.3), as an optax-style (init, update) pair.

The tuning period is split into windows; after each window the acceptance rate
M_j of every component j is compared with a target L and its proposal scale is
moved by exponential averaging, unless M_j is already inside the dead band
[L - delta, L + delta].  After the tuning period the scales are frozen (the
caller simply stops calling ``update``), so the chain that follows is a plain
time-homogeneous Metropolis chain.

Two rules:

* ``rule="thesis"``: the thesis' update on the proposal *covariance*
  Sigma = s^2 I, literally  Sigma' = Sigma (1 - alpha) -/+ C alpha  (minus when
  M_j < L - delta, plus when M_j > L + delta), floored at ``min_scale**2``.
  Needs C in squared position units; it converges only within ~C of the ideal.
* ``rule="multiplicative"`` (default): s' = s * exp(alpha * (M_j - L) / L) on the
  log scale.  Scale-free (no C to choose), so one setting works for beacons 1 m
  apart and 100 m apart; this is the form used by the localization code.

Usable by any kernel that reports accepted/proposed counts per component.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

__all__ = ["ScaleAdaptState", "ScaleAdaptation", "scale_adaptation"]


class ScaleAdaptState(NamedTuple):
    scale: object  # proposal scale per component (any shape)
    n_windows: object  # windows completed so far (scalar int)


class ScaleAdaptation(NamedTuple):
    init: object
    update: object


def scale_adaptation(
    target: float = 0.44,
    alpha: float = 0.5,
    delta: float = 0.05,
    rule: str = "multiplicative",
    C: float = 1.0,
    min_scale: float = 1e-6,
    max_scale: float = 1e6,
) -> ScaleAdaptation:
    """Return ``ScaleAdaptation(init, update)``.

    init(scale) -> ScaleAdaptState
    update(state, accepted, proposed) -> ScaleAdaptState, where accepted/proposed
    are the counts of the window just finished (broadcastable to ``scale``);
    components with no proposal in the window keep their scale.
    """
    t = np.asarray(target, float)
    if t.size == 0 or not np.all((t > 0.0) & (t < 1.0)):  # also a per-component array (broadcast to the scales)
        raise ValueError(f"target acceptance must be in (0, 1), got {target}")
    target = float(t) if t.ndim == 0 else t
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"alpha must be in (0, 1], got {alpha}")
    if delta < 0:
        raise ValueError(f"delta must be >= 0, got {delta}")
    if rule not in ("multiplicative", "thesis"):
        raise ValueError(f"rule must be 'multiplicative' or 'thesis', got {rule!r}")

    def init(scale):
        return ScaleAdaptState(jnp.asarray(scale), jnp.zeros((), jnp.int32))

    def update(state: ScaleAdaptState, accepted, proposed):
        s = state.scale
        proposed = jnp.asarray(proposed, s.dtype)
        rate = jnp.asarray(accepted, s.dtype) / jnp.maximum(proposed, 1.0)
        low = rate < target - delta
        high = rate > target + delta
        if rule == "multiplicative":
            new = s * jnp.exp(alpha * (rate - target) / target)
        else:
            cov = s * s
            new_cov = jnp.where(low, cov * (1 - alpha) - C * alpha, cov * (1 - alpha) + C * alpha)
            new = jnp.sqrt(jnp.maximum(new_cov, min_scale**2))
        new = jnp.where((low | high) & (proposed > 0), new, s)
        new = jnp.clip(new, min_scale, max_scale)
        return ScaleAdaptState(new, state.n_windows + 1)

    return ScaleAdaptation(init, update)
