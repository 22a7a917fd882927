"""Level One's inputs (Ch.3 §2.1): the events (``as_events``), the MCEM settings (``MCEMSettings``) and
their validation, and the setup of a run (``_setup``: data-dependent defaults, the initial ownership;
``_initial_theta``: theta_0 for one ln SSL).  The EM loop itself is in :mod:`.em`, which re-exports
``MCEMSettings`` and ``as_events``."""

from __future__ import annotations

import math
import numbers
import os
import warnings
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..io.events import Events, EventsWarning, events_from_arrays, load_events
from ..models.ownership import FAMILIES, initial_params, loglik, make_data, make_params
from .sampler import default_stride

#: ``loglik`` as one compiled program per shape (run eagerly it compiles each of its ~60 operations apart)
_loglik = jax.jit(loglik, static_argnames=("n_agents", "family"))

__all__ = ["MCEMSettings", "as_events"]


def _is_int(x) -> bool:
    return isinstance(x, (numbers.Integral, np.integer)) and not isinstance(x, (bool, np.bool_))


def as_events(events, labels=None) -> Events:
    """An ``Events`` from: an ``Events``; a CSV path; a ``Traffic`` (or anything with ``times`` and
    ``sensor``); or a pair ``(times, sensors)`` of sensor labels or integer indices."""
    if isinstance(events, Events):
        ev = events
    elif isinstance(events, (str, os.PathLike)):
        ev = load_events(events)
    else:
        if hasattr(events, "times") and hasattr(events, "sensor"):
            times, sensors = events.times, events.sensor
            if labels is None and hasattr(events, "graph"):
                labels = [str(i) for i in range(events.graph.n_nodes)]
        elif isinstance(events, (tuple, list)) and len(events) == 2:
            times, sensors = events
        else:
            raise ValueError(
                "events must be an Events, a CSV path, a Traffic, or a (times, sensors) pair; "
                f"got {type(events).__name__}"
            )
        try:
            t = np.asarray(times, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("events: times must be numbers") from None
        s = np.asarray(sensors)
        if s.ndim != 1:
            raise ValueError(f"events: sensors must be 1-d, got shape {s.shape}")
        if labels is None and s.size and np.issubdtype(s.dtype, np.integer):
            if s.min() < 0:
                raise ValueError("events: integer sensor indices must be >= 0")
            labels = [str(i) for i in range(int(s.max()) + 1)]
        ev = events_from_arrays(t, s.tolist(), labels=labels)
        ev = _drop_exact_duplicates(ev)
    return ev


def _drop_exact_duplicates(ev: Events) -> Events:
    """Arrays passed in a notebook get the CSV loader's rule for exact duplicate (time, sensor) rows: dropped,
    with a warning (a detector cannot fire twice at one instant, and the copy would invent a zero-delay
    self-loop); sensors are kept as given (``io.events.clean_events`` also drops sparse ones, for files)."""
    t, s = np.asarray(ev.times, float), np.asarray(ev.sensor, np.int64)
    _, first = np.unique(np.stack([t, s.astype(float)], 1), axis=0, return_index=True)
    if first.size == t.size:
        return ev
    keep = np.sort(first)
    warnings.warn(
        f"events: dropped {t.size - keep.size} exact duplicate (time, sensor) row(s)", EventsWarning, stacklevel=3
    )
    return events_from_arrays(t[keep], [ev.labels[i] for i in s[keep]], labels=list(ev.labels))


def _check_ln_ssl(name, v) -> float:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or math.isnan(v) or v == math.inf:
        raise ValueError(f"{name} must be a real number or -inf, got {v!r}")
    return float(v)


def _check_ln_ssl_values(values) -> tuple:
    """The ln SSL values of a batch: a non-empty sequence of distinct reals or -inf."""
    if isinstance(values, (str, bytes)) or isinstance(values, numbers.Number):
        raise ValueError(f"ln_ssl_values must be a non-empty sequence, got {values!r}")
    try:
        vals = list(values)
    except TypeError:
        raise ValueError(f"ln_ssl_values must be a non-empty sequence, got {values!r}") from None
    if not vals:
        raise ValueError("ln_ssl_values must be non-empty")
    vals = [_check_ln_ssl("ln_ssl_values: every value", v) for v in vals]
    if len(set(vals)) != len(vals):
        raise ValueError(f"ln_ssl_values has duplicate values: {vals}")
    return tuple(vals)


def _real_at_least(name, v, lo, strict=False) -> float:
    """A finite real (not a bool) >= lo (> lo with ``strict``), as float; ValueError naming ``name`` otherwise."""
    ok = (
        not isinstance(v, (bool, np.bool_))
        and isinstance(v, numbers.Real)
        and math.isfinite(v)
        and (v > lo if strict else v >= lo)
    )
    if not ok:
        raise ValueError(f"{name} must be a finite number {'>' if strict else '>='} {lo:g}, got {v!r}")
    return float(v)


# integer fields of MCEMSettings and their smallest allowed value
_INT_MIN = {
    "K": 1,
    "n_chains": 1,
    "max_iter": 1,
    "patience": 1,
    "n_single": 0,
    "n_swap": 0,
    "min_burnin": 0,
    "max_burnin": 1,
}


@dataclass(frozen=True)
class MCEMSettings:
    """Level-One (MCEM) settings, validated on construction (a ValueError naming the field).

    * ``K`` samples per chain per E-step (thesis default 20); ``n_chains`` chains in the
      sampler's trailing axis: the M-step pools their K * n_chains samples, and with
      two or more the result reports the R-hat of the edge probabilities across chains;
    * ``max_iter``, ``tol``, ``patience``: the stopping rule (module docstring);
    * ``stride``, ``n_single``, ``n_swap``, ``min_burnin``, ``max_burnin``: the E-step
      (``sampler.estep``; ``stride`` None: ``sampler.default_stride(N)``; ``n_swap`` > 0
      adds tail-swap steps, not in the thesis);
    * ``mu0``, ``sd0``, ``min_sd``: initial delay mean and sd and the sd floor (None:
      from the data, module docstring); ``ss_pseudocount``, ``a_pseudocount``: see ``mstep``.
    """

    K: int = 20
    family: str = "truncnorm"
    n_chains: int = 2
    max_iter: int = 50
    tol: float = 0.01
    patience: int = 2
    stride: int | None = None
    n_single: int = 1
    n_swap: int = 0
    min_burnin: int = 1
    max_burnin: int = 200
    mu0: float | None = None
    sd0: float | None = None
    min_sd: float | None = None
    ss_pseudocount: float = 1.0
    a_pseudocount: float = 0.0

    def __post_init__(self):
        for name, lo in _INT_MIN.items():
            v = getattr(self, name)
            if not _is_int(v) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
            object.__setattr__(self, name, int(v))
        if self.family not in FAMILIES:
            raise ValueError(f"family must be one of {FAMILIES}, got {self.family!r}")
        if self.stride is not None:
            if not _is_int(self.stride) or self.stride < 2:
                raise ValueError(f"stride must be an integer >= 2, got {self.stride!r}")
            object.__setattr__(self, "stride", int(self.stride))
        for name in ("tol", "ss_pseudocount", "a_pseudocount"):
            object.__setattr__(self, name, _real_at_least(name, getattr(self, name), 0.0))
        for name in ("mu0", "sd0", "min_sd"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _real_at_least(name, getattr(self, name), 0.0, strict=True))

    @classmethod
    def resolve(cls, settings=None, **overrides) -> MCEMSettings:
        """``settings`` (default ``MCEMSettings()``) with the fields in ``overrides`` replaced.

        TypeError for a keyword that is no field; ValueError for a bad value or a ``settings`` of another type."""
        if settings is None:
            settings = cls()
        elif not isinstance(settings, cls):
            raise ValueError(f"settings must be an MCEMSettings, got {type(settings).__name__}")
        unknown = sorted(set(overrides) - {f.name for f in fields(cls)})
        if unknown:
            raise TypeError(f"unknown MCEMSettings field(s) {unknown}; the fields are {[f.name for f in fields(cls)]}")
        return replace(settings, **overrides) if overrides else settings


class _Setup(NamedTuple):
    """Everything a Level-One run needs besides ln SSL (validated)."""

    ev: Events
    data: object  # OwnershipData
    n: int
    m: int
    owner: jax.Array  # (n, C) int32 initial ownership
    mcem: MCEMSettings
    settings: dict  # the resolved settings, as recorded in the result
    positions: np.ndarray | None


def _check_n_agents(n_agents):
    if not _is_int(n_agents) or n_agents < 1:
        raise ValueError(f"n_agents must be an integer >= 1, got {n_agents!r}")


def _initial_owner(rng, init_owner, n, n_agents, n_chains) -> jax.Array:
    if init_owner is None:
        owner = rng.integers(0, n_agents, size=(n, n_chains))
    else:
        owner = np.asarray(init_owner)
        if owner.shape == (n,):
            owner = np.repeat(owner[:, None], n_chains, axis=1)
        if owner.shape != (n, n_chains) or not np.issubdtype(owner.dtype, np.integer):
            raise ValueError(
                f"init_owner must be integer with shape ({n},) or ({n}, {n_chains}), got {owner.dtype} {owner.shape}"
            )
        if owner.min() < 0 or owner.max() >= n_agents:
            raise ValueError(f"init_owner: agent labels must lie in 0..{n_agents - 1}")
    return jnp.asarray(owner, jnp.int32)


def _setup(events, n_agents, s: MCEMSettings, seed, init_owner, labels, positions) -> _Setup:
    """Load the events, fill in the data-dependent defaults of ``s`` and draw the initial ownership from
    ``np.random.default_rng(seed)`` (``n_agents`` and ``ln_ssl`` are checked first by the callers)."""
    if not _is_int(seed):
        raise ValueError(f"seed must be an integer, got {seed!r}")
    ev = as_events(events, labels)
    n, m = len(ev), ev.n_sensors
    if m < 2:
        raise ValueError(f"events: only {m} distinct sensor(s); topology inference needs at least 2")
    if n < n_agents:
        raise ValueError(f"events: {n} events but n_agents = {n_agents}; need at least one event per agent")
    span = float(ev.times[-1] - ev.times[0])
    if not span > 0:
        raise ValueError("events: all events have the same time; delays cannot be estimated")
    mu0 = n_agents * span / n if s.mu0 is None else s.mu0
    sd0 = mu0 if s.sd0 is None else s.sd0
    min_sd = 0.01 * mu0 if s.min_sd is None else s.min_sd
    for name, v in (("mu0", mu0), ("sd0", sd0), ("min_sd", min_sd)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    if positions is not None:
        positions = np.asarray(positions, float)
        if positions.shape != (m, 2):
            raise ValueError(f"positions must have shape ({m}, 2), got {positions.shape}")
    owner = _initial_owner(np.random.default_rng(seed), init_owner, n, n_agents, s.n_chains)
    stride = default_stride(n_agents) if s.stride is None else s.stride
    settings = dict(
        seed=int(seed),
        tol=s.tol,
        patience=s.patience,
        max_iter=s.max_iter,
        stride=stride,
        n_single=s.n_single,
        n_swap=s.n_swap,
        min_burnin=s.min_burnin,
        max_burnin=s.max_burnin,
        mu0=mu0,
        sd0=sd0,
        min_sd=min_sd,
        ss_pseudocount=s.ss_pseudocount,
        a_pseudocount=s.a_pseudocount,
    )
    return _Setup(ev, make_data(ev.times, ev.sensor, m), n, m, owner, s, settings, positions)


def _initial_theta(su: _Setup, n_agents, ln_ssl, family, init=None):
    """theta_0 for one ln SSL (``init``: the (A, mu, sd) overrides of ``_warm_start``, None entries meaning
    the uniform start); ValueError when the initial ownership has zero likelihood under it."""
    theta = initial_params(su.m, su.settings["mu0"], su.settings["sd0"], float(ln_ssl))
    if init is not None and any(x is not None for x in init):
        parts = [theta.A, theta.mu, theta.sd]
        for k, x in enumerate(init):
            if x is not None:
                parts[k] = x
        theta = make_params(*parts, float(ln_ssl))
    ll0 = np.asarray(_loglik(su.data, theta, su.owner, n_agents=n_agents, family=family))
    if not np.all(np.isfinite(ll0)):
        raise ValueError("init_owner has zero likelihood under the initial theta")
    return theta
