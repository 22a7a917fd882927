"""Level One (Ch.3 §2.1): Monte Carlo EM over the ownership vector.

    WHILE change(theta_i, theta_{i-1}) > tol
        draw L until p(L, O | theta) stops increasing        (burn-in heuristic)
        draw K samples L^(1..K)                               (E-step, ``sampler.estep``)
        theta_i <- closed-form ML update from the K samples   (M-step, ``mstep.mstep``)

Choices the thesis leaves open (documented, all overridable):

* initial theta: no topology belief (``ownership.initial_params``): A uniform,
  every edge the same truncated normal with mean mu0 = N * (t_last - t_first) / n
  -- the mean time between two detections of one agent when N agents share
  the n detections -- and sd0 = mu0 (broad);
  or a warm start (``init_A``, ``init_mu``, ``init_sd``; thesis Ch.8 §2): ``init_A="ordering"``
  takes A from the Ch.4 ordering-only estimate of the same events (``ordering.infer.order_topology``,
  greedy, N = ``n_agents``; ``OrderingResult.initial_A``), or pass an ``OrderingResult`` or a matrix;
  ``init_mu="ordering"`` adds its edges' delays from the events' times (``ordering.delays.ordering_delays``:
  median and MAD of the windows the inferred graph explains one way; other edges keep mu0, sd0);
* initial ownership: uniform at random (seeded);
* each E-step starts from the previous E-step's last sample (warm start);
* two chains by default (``MCEMSettings.n_chains``), in the sampler's trailing
  axis; the M-step pools their samples, and every iteration records the R-hat
  across chains of the per-sample edge probabilities (``metrics.edge_rhat``);
* ``tol`` applies to ``mstep.theta_change``: the largest absolute change of an
  entry of A's sensor rows and the largest probability-weighted relative change
  of a mean delay; EM stops after ``patience`` (default 2) consecutive
  iterations below ``tol`` (a single one can be Monte Carlo luck);
* ``min_sd`` (default 0.01 mu0) floors every fitted delay sd;
* ``ss_pseudocount = 1`` on the source/sink row and column (see ``mstep``).
"""

from __future__ import annotations

import math
import numbers
import os
import time
import warnings
from dataclasses import dataclass, fields, replace
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..io.events import Events, EventsWarning, events_from_arrays, load_events
from ..mcmc.sharding import shard_axis
from ..models.ownership import (
    FAMILIES,
    OwnershipParams,
    initial_params,
    loglik,
    make_data,
    make_params,
    validate_params,
)
from .metrics import edge_rhat, max_edge_rhat
from .mstep import mstep, theta_change, transition_stats
from .ordering.delays import ordering_delays
from .ordering.infer import order_topology
from .result import TopologyResult
from .sampler import default_stride, estep

__all__ = ["MCEMSettings", "as_events", "infer_topology", "infer_topology_batch"]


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
    ll0 = np.asarray(loglik(su.data, theta, su.owner, n_agents, family))
    if not np.all(np.isfinite(ll0)):
        raise ValueError("init_owner has zero likelihood under the initial theta")
    return theta


def _warm_start(su: _Setup, n_agents, init_A, init_mu, init_sd):
    """Validated (A (M+1, M+1) or None, mu, sd) of a warm start and its name for the settings.

    ``init_A``: None (uniform), ``"ordering"`` (the Ch.4 greedy estimate of these events at N = ``n_agents``),
    an object with ``initial_A()`` (an ``OrderingResult``), or a matrix: (M+1, M+1) with the source/sink
    last, or the (M, M) sensor block, whose rows' missing mass goes to the source/sink (the source/sink row
    is then uniform over the sensors)."""
    m = su.m
    name = "uniform"
    A = None
    if isinstance(init_mu, str):
        if init_mu != "ordering" or init_sd is not None:
            raise ValueError(f"init_mu must be None, 'ordering' (then without init_sd) or an array, got {init_mu!r}")
        if not (isinstance(init_A, str) and init_A == "ordering") and not hasattr(init_A, "initial_A"):
            raise ValueError("init_mu='ordering' needs init_A='ordering' or an OrderingResult")
    if isinstance(init_A, str):
        if init_A != "ordering":
            raise ValueError(f"init_A must be None, 'ordering', an OrderingResult or a matrix, got {init_A!r}")

        init_A = order_topology(np.asarray(su.ev.sensor, np.int64), n_agents, labels=list(su.ev.labels))
        name = "ordering"
    if isinstance(init_mu, str):  # delays of the ordering estimate's edges from the events' times
        mu_o, sd_o, _ = ordering_delays(su.ev.times, su.ev.sensor, init_A.adjacency, init_A.n_agents)
        have = np.isfinite(mu_o) & (mu_o > 0)
        init_mu = np.where(have, mu_o, su.settings["mu0"])
        init_sd = np.where(have, np.maximum(np.nan_to_num(sd_o), su.settings["min_sd"]), su.settings["sd0"])
    if init_A is not None and hasattr(init_A, "initial_A"):
        if tuple(init_A.labels) != tuple(su.ev.labels):
            raise ValueError(
                f"init_A: the ordering result's sensors {list(init_A.labels)[:5]} are not the "
                f"events' {list(su.ev.labels)[:5]}"
            )
        init_A, name = init_A.initial_A(), "ordering" if name == "ordering" else "ordering_result"
    if init_A is not None:
        A = np.asarray(init_A, np.float64)
        if A.shape == (m, m):
            full = np.zeros((m + 1, m + 1))
            full[:m, :m] = A
            full[:m, m] = 1.0 - A.sum(1)
            full[m, :m] = 1.0 / m
            A = full
        if A.shape != (m + 1, m + 1):
            raise ValueError(f"init_A must have shape ({m}, {m}) or ({m + 1}, {m + 1}), got {A.shape}")
        if not np.all(np.isfinite(A)) or np.any(A < -1e-12) or np.any(np.abs(A.sum(1) - 1.0) > 1e-6):
            raise ValueError("init_A must be finite, >= 0, with rows summing to 1 (an (M, M) block: row sums <= 1)")
        A = np.clip(A, 0.0, None)
        name = "matrix" if name == "uniform" else name
    out = [A]
    for label, x in (("init_mu", init_mu), ("init_sd", init_sd)):
        if x is not None:
            x = np.asarray(x, np.float64)
            if x.shape != (m, m) or not np.all(np.isfinite(x)) or np.any(x <= 0):
                raise ValueError(f"{label} must be a ({m}, {m}) array of finite values > 0")
        out.append(x)
    return tuple(out), name


def _history_entry(it, change, res, stats, A_new, n_swap, seconds, rhat) -> dict:
    """One EM iteration's record, from one problem's E-step result and statistics (JAX or NumPy arrays)."""
    nb = int(res.n_burnin)
    burn = np.asarray(res.burnin_loglik)[: nb + 1].mean(1)
    sll = np.asarray(res.sample_loglik).mean(1)
    prop, acc, cand = (np.asarray(x).sum() for x in (res.proposed, res.accepted, res.candidates))
    n_inner = float(stats.n_inner)
    return {
        "iteration": it + 1,
        "change": change,
        "n_burnin": nb,
        "burnin_loglik": burn.tolist(),
        "sample_loglik": sll.tolist(),
        "mean_sample_loglik": float(sll.mean()),
        "r_data": float(1.0 - float(stats.n_outlier) / n_inner) if n_inner else float("nan"),
        "acceptance_rate": float(acc / prop) if prop else float("nan"),
        "skipped_fraction": float(1.0 - prop / cand) if cand else float("nan"),
        "proposals": int(prop),
        "swap_acceptance_rate": (
            float(np.asarray(res.swap_accepted).sum() / np.asarray(res.swap_proposed).sum()) if n_swap else float("nan")
        ),
        "max_edge_rhat": max_edge_rhat(rhat, A_new),
        "A": np.asarray(A_new, np.float64),
        "seconds": seconds,
    }


def _print_entry(h, prefix=""):
    print(
        f"{prefix}iter {h['iteration']:3d}  change {h['change']:.4f}  burn-in {h['n_burnin']:3d}  "
        f"loglik {h['mean_sample_loglik']:.1f}  r_data {h['r_data']:.3f}  acc {h['acceptance_rate']:.3f}  "
        f"edge R-hat {h['max_edge_rhat']:.3f}  {h['seconds']:.2f}s",
        flush=True,
    )


def _result(su: _Setup, theta, n_agents, history, converged, wall, samples, rhat, settings):
    theta_np = OwnershipParams(*(np.asarray(x, np.float64) for x in theta))
    validate_params(theta_np, su.m)
    return TopologyResult(
        theta=theta_np,
        labels=tuple(su.ev.labels),
        n_agents=int(n_agents),
        family=su.mcem.family,
        K=su.mcem.K,
        n_chains=su.mcem.n_chains,
        history=history,
        converged=bool(converged),
        wall_time_s=wall,
        samples=np.asarray(samples),
        times=np.asarray(su.ev.times),
        sensor=np.asarray(su.ev.sensor),
        settings=settings,
        positions=su.positions,
        edge_rhat=rhat,
    )


def infer_topology(
    events,
    n_agents: int,
    ln_ssl: float,
    settings: MCEMSettings | None = None,
    seed: int = 0,
    *,
    init_owner=None,
    labels=None,
    positions=None,
    verbose: bool = False,
    init_A=None,
    init_mu=None,
    init_sd=None,
    **overrides,
) -> TopologyResult:
    """Level-One topology inference with N = ``n_agents`` agents and source/sink likelihood exp(``ln_ssl``).

    ``settings``: an ``MCEMSettings`` (default ``MCEMSettings()``); keyword arguments
    named like its fields replace them (``infer_topology(ev, 4, -10.0, K=20, n_swap=4)``).
    ``init_owner``: the initial ownership ((n,) or (n, n_chains) agent labels; default
    uniform at random from ``seed``); ``labels``: sensor names for a (times, sensors)
    pair; ``positions``: (M, 2) sensor positions kept for plotting; ``init_A``, ``init_mu``,
    ``init_sd``: a warm start (``_warm_start``; ``init_A="ordering"``: the Ch.4 ordering-only
    estimate), recorded as ``settings["init_A"]``.
    The batch of one of ``infer_topology_batch`` (same randomness, same results).
    Returns a ``TopologyResult`` (``.summary()``, ``.plot()``, ``.graph``, ``.save(dir)``).
    """
    _check_n_agents(n_agents)
    ln_ssl = _check_ln_ssl("ln_ssl", ln_ssl)
    return infer_topology_batch(
        events,
        n_agents,
        [ln_ssl],
        settings,
        seed,
        init_owner=init_owner,
        labels=labels,
        positions=positions,
        verbose=verbose,
        init_A=init_A,
        init_mu=init_mu,
        init_sd=init_sd,
        **overrides,
    )[0]


def _cell(tree, b):
    """Cell ``b`` of a NamedTuple of batched (host) arrays; None fields stay None."""
    return type(tree)(*(None if x is None else x[b] for x in tree))


def _one_cell(
    key, own, th, data, min_sd, a_pc, ss_pc, *, n_agents, K, stride, n_single, n_swap, family, min_burnin, max_burnin
):
    """One MCEM iteration of one problem: (EStepResult, TransitionStats, new theta, per-sample edge
    probabilities (C, K, M+1, M+1) or None with one chain).  A sample's edge probabilities are the transition
    matrix the M-step fits from that one ownership sample."""
    res = estep(
        key,
        own,
        data,
        th,
        n_agents=n_agents,
        K=K,
        stride=stride,
        n_single=n_single,
        n_swap=n_swap,
        family=family,
        min_burnin=min_burnin,
        max_burnin=max_burnin,
    )
    k, n, c = res.samples.shape
    pooled = jnp.transpose(res.samples, (1, 0, 2)).reshape(n, k * c)  # column k * c + chain
    stats = transition_stats(data, th, pooled, n_agents=n_agents, family=family)
    new = mstep(stats, th, min_sd, a_pc, ss_pc)
    probs = None
    if c > 1:

        def sample_A(o):
            return mstep(transition_stats(data, th, o, n_agents=n_agents, family=family), th, min_sd, a_pc, ss_pc).A

        probs = jnp.swapaxes(jax.vmap(sample_A, in_axes=1)(pooled).reshape((k, c) + th.A.shape), 0, 1)
    return res, stats, new, probs


@partial(
    jax.jit, static_argnames=("n_agents", "K", "stride", "n_single", "n_swap", "family", "min_burnin", "max_burnin")
)
def _batch_iteration(key, owner, data, theta, live, min_sd, a_pseudocount, ss_pseudocount, **kw):
    """One MCEM iteration of every cell of a batch: ``_one_cell`` vmapped over the leading cell axis of
    ``owner`` (B, n, C) and ``theta`` (a batch of one runs ``_one_cell`` itself); ``key`` is shared (every cell
    uses the key sequence of its own unbatched run, and those are all the same: one seed).  ``live`` (B,)
    marks the cells whose update is kept: the others keep their theta and owner (they are computed, and their
    results discarded).  Returns (EStepResult, TransitionStats, new theta, edge probabilities or None, next
    theta, next owner), all with the leading cell axis."""

    def one(own, th):
        return _one_cell(key, own, th, data, min_sd, a_pseudocount, ss_pseudocount, **kw)

    if owner.shape[0] == 1:
        out = one(owner[0], jax.tree_util.tree_map(lambda x: x[0], theta))
        res, stats, new, probs = jax.tree_util.tree_map(lambda x: x[None], out)
    else:
        res, stats, new, probs = jax.vmap(one)(owner, theta)

    def keep(a, b):
        return jnp.where(live.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)

    theta_next = jax.tree_util.tree_map(keep, new, theta)
    owner_next = keep(res.samples[:, -1], owner)
    return res, stats, new, probs, theta_next, owner_next


def infer_topology_batch(
    events,
    n_agents: int,
    ln_ssl_values,
    settings: MCEMSettings | None = None,
    seed: int = 0,
    *,
    init_owner=None,
    labels=None,
    positions=None,
    verbose: bool = False,
    init_A=None,
    init_mu=None,
    init_sd=None,
    **overrides,
) -> list:
    """``infer_topology`` for every value of ``ln_ssl_values`` at one N, as one vectorised run.

    For one N every ln SSL shares every array shape, so the cells run together:
    each EM iteration is one jitted call vmapping the E-step and the M-step over a
    leading cell axis of theta and the ownership (``_batch_iteration``).  Returns a
    list of ``TopologyResult``, one per value, in the given order.

    * Randomness: every cell uses the same initial ownership (``np.random.default_rng(seed)``,
      or ``init_owner``) and the same key sequence (``jax.random.key(seed)``, split once
      per iteration), so cell v reproduces ``infer_topology(..., ln_ssl=v, seed=seed)`` up
      to floating-point reassociation in the vectorised kernels (bit for bit on CPU in the
      tests).  Reassociation can flip a comparison that sits on a tie -- a Metropolis test,
      or the burn-in rule's comparison of chain log likelihoods -- and let the chain part
      from the unbatched one.  Seen: an ln SSL above the delay densities everywhere,
      where every transition goes through the source/sink and the likelihood is flat
      to float32 rounding; there the burn-in lengths and samples differ, theta (which
      then does not depend on the ownership) does not.
    * Convergence per cell: the stopping rule (``theta_change`` < ``tol`` for
      ``patience`` consecutive iterations, or ``max_iter``) is applied to each cell
      alone.  A stopped cell's theta, ownership and history are frozen; it is still
      computed in the batch (dropping it would change the batch shape and
      recompile), its results discarded.  The run ends when every cell has stopped.
      The E-step's burn-in loop of the batch runs until the slowest cell is done
      (the others' states are held, not advanced).
    * Timing: ``wall_time_s`` of each result, and the ``seconds`` of each history
      entry, are the batch's wall time (whole run; that iteration) divided by the
      number of cells, so that they add up over the cells to the batch's total.
      ``settings["batch_size"]`` is the number of cells.

    Everything else (arguments, validation, history entries, the result) is as in
    ``infer_topology``.
    """
    _check_n_agents(n_agents)
    values = _check_ln_ssl_values(ln_ssl_values)
    s = MCEMSettings.resolve(settings, **overrides)
    su = _setup(events, n_agents, s, seed, init_owner, labels, positions)
    B = len(values)
    init, init_name = _warm_start(su, n_agents, init_A, init_mu, init_sd)
    su.settings["init_A"] = init_name
    su.settings["init_delays"] = (
        "ordering" if isinstance(init_mu, str) else bool(init_mu is not None or init_sd is not None)
    )
    thetas = [_initial_theta(su, n_agents, v, s.family, init) for v in values]
    theta = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *thetas)
    owner = jnp.broadcast_to(su.owner, (B,) + su.owner.shape)
    owner = shard_axis(owner, -1, what="the MCEM chains (n_chains)")  # several devices: chains split over them
    kw = dict(
        n_agents=n_agents,
        K=s.K,
        stride=su.settings["stride"],
        n_single=s.n_single,
        n_swap=s.n_swap,
        family=s.family,
        min_burnin=s.min_burnin,
        max_burnin=s.max_burnin,
    )
    key = jax.random.key(seed)
    histories = [[] for _ in range(B)]
    live = np.ones(B, bool)
    calm = np.zeros(B, int)
    converged = np.zeros(B, bool)
    final = [None] * B  # (theta, samples, edge R-hat) of each cell once it stops
    t_start = time.perf_counter()
    for it in range(s.max_iter):
        t0 = time.perf_counter()
        key, sub = jax.random.split(key)
        res, stats, new, probs, theta_next, owner_next = _batch_iteration(
            sub,
            owner,
            su.data,
            theta,
            jnp.asarray(live),
            su.settings["min_sd"],
            s.a_pseudocount,
            s.ss_pseudocount,
            **kw,
        )
        res_h, stats_h, old_h, new_h, probs_h = jax.device_get((res._replace(samples=None), stats, theta, new, probs))
        seconds = (time.perf_counter() - t0) / B
        for b in np.flatnonzero(live):
            new_b = _cell(new_h, b)
            change = theta_change(_cell(old_h, b), new_b)
            rhat = None if probs_h is None else edge_rhat(probs_h[b])
            h = _history_entry(it, change, _cell(res_h, b), _cell(stats_h, b), new_b.A, s.n_swap, seconds, rhat)
            histories[b].append(h)
            if verbose:
                _print_entry(h, f"ln SSL {values[b]:g}  " if B > 1 else "")
            calm[b] = calm[b] + 1 if change < s.tol else 0
            converged[b] = calm[b] >= s.patience
            if converged[b] or it == s.max_iter - 1:
                final[b] = (new_b, np.asarray(res.samples[b]), rhat)
                live[b] = False
        theta, owner = theta_next, owner_next
        if not live.any():
            break
    wall = (time.perf_counter() - t_start) / B
    return [
        _result(
            su,
            final[b][0],
            n_agents,
            histories[b],
            converged[b],
            wall,
            final[b][1],
            final[b][2],
            dict(su.settings, batch_size=B),
        )
        for b in range(B)
    ]
