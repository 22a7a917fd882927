"""Semi-Markov ownership log likelihood p(L, O | theta) (thesis Ch.3 §2.1-2.3).

Observations ``O = (t_k, s_k)``, k = 0..n-1, sorted by time; sensors 0..M-1.
An ownership vector ``L`` (``owner[k]`` in 0..N-1) splits O into N agent
trajectories: agent a's trajectory is the time-ordered subsequence
``k_1 < k_2 < ... < k_r`` of the observations it owns.  With the source/sink
node SS = M (the LAST row/column of A) its log likelihood is

    log a[SS, s_k1]                                  (it enters through SS)
  + sum_{q<r} score(k_q -> k_{q+1})                  (its transitions)
  + log a[s_kr, SS]                                  (it leaves through SS)

and ``log p(L, O | theta)`` is the sum over agents.  An agent that owns no
observation contributes 0 (it never left the source/sink node).  A transition
u -> v (sensors i = s_u, j = s_v, delay dt = t_v - t_u >= 0) scores

    direct   log a_ij + log f_ij(dt)                  if a_ij > 0 and log f_ij(dt) >= ln_ssl
    outlier  log a_{i,SS} + ln_ssl + log a_{SS,j}     otherwise

i.e. a delay whose density under the current belief is below the Source Sink
Likelihood (SSL, Fig. 3.3-3.4) is explained as a trip through the source/sink
node: the delay is scored at the SSL and the transition counts as i -> SS and
SS -> j.  An edge with a_ij = 0 has no delay distribution (the M-step gives
a_ij = 0 exactly when no direct transition used it), so its delays always go
through SS.  ``ln_ssl = -inf`` (SSL = 0) switches the mixture off.

Delay densities f_ij (``family``):

* ``"truncnorm"``: normal(mu_ij, sd_ij) truncated to dt >= 0, normalised:
  log f = log N(dt; mu, sd) - log Phi(mu / sd).
* ``"gamma"``: gamma with mean mu_ij and sd sd_ij (shape (mu/sd)^2, scale
  sd^2/mu), evaluated at max(dt, 1e-6 mu) so that a zero delay never scores
  +inf when the shape is < 1.

theta is ``OwnershipParams(A, mu, sd, ln_ssl)``: A (M+1, M+1) row-stochastic
with SS last, mu/sd (M, M) per sensor-to-sensor edge, ln_ssl a scalar.

Local change (Observation Exchange Proposal, Eq. 3.2).  Moving observation k
from its agent y to agent x changes only the edges next to k:

    delta = - e(p_y, k) - e(k, n_y) + e(p_y, n_y)         (k leaves T_y)
            + e(p_x, k) + e(k, n_x) - e(p_x, n_x)         (k joins T_x)

where p_a / n_a are agent a's last observation before k / first after k (the
sentinels -1 / n mean "none": e(-1, v) = log a[SS, s_v], e(u, n) =
log a[s_u, SS], e(-1, n) = 0).  ``move_delta`` is that formula given the
neighbours, ``local_delta`` finds the neighbours by a full search.

Exchanging the trajectory tails of agents x and y after a cut (an optional
second move of the sampler, not in the thesis) changes only the two edges
across the cut (``swap_delta`` / ``numpy_swap_delta``).

Plain NumPy float64 oracles (``numpy_*``) sit beside every JAX function; the JAX
versions broadcast over trailing chain axes (``owner`` of shape (n, *chains)).
"""

from __future__ import annotations

import numbers
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .ownership_numpy import (
    numpy_delay_logpdf,
    numpy_edge,
    numpy_local_delta,
    numpy_loglik,
    numpy_neighbours,
    numpy_swap_delta,
    numpy_trajectories,
)
from .ownership_types import (
    _GAMMA_DT_FLOOR,
    _LOG_SQRT_2PI,
    FAMILIES,
    KIND_DIRECT,
    KIND_EMPTY,
    KIND_END,
    KIND_OUTLIER,
    KIND_START,
    OwnershipData,
    OwnershipParams,
)

__all__ = [
    "FAMILIES",
    "KIND_EMPTY",
    "KIND_START",
    "KIND_END",
    "KIND_DIRECT",
    "KIND_OUTLIER",
    "OwnershipData",
    "OwnershipParams",
    "EdgeTables",
    "edge_tables",
    "make_data",
    "make_params",
    "validate_params",
    "initial_params",
    "delay_logpdf",
    "edge_terms",
    "edge_score",
    "successors",
    "loglik",
    "neighbours",
    "move_delta",
    "swap_delta",
    "local_delta",
    "numpy_delay_logpdf",
    "numpy_edge",
    "numpy_trajectories",
    "numpy_loglik",
    "numpy_neighbours",
    "numpy_local_delta",
    "numpy_swap_delta",
]


def make_data(times, sensor, n_sensors: int | None = None, xp=jnp) -> OwnershipData:
    """Validated data: times finite and non-decreasing, sensors integers in 0..n_sensors-1.

    Times are shifted to start at 0 (only differences matter; this keeps float32 precise).
    ``xp=np`` returns float64 NumPy arrays (for the oracles).
    """
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    s_raw = np.asarray(sensor).reshape(-1)
    if t.shape[0] == 0:
        raise ValueError("times: no observations")
    if s_raw.shape[0] != t.shape[0]:
        raise ValueError(f"sensor: {s_raw.shape[0]} entries but {t.shape[0]} times")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"times: observation {int(np.flatnonzero(~np.isfinite(t))[0])} is not finite")
    if np.any(np.diff(t) < 0):
        first = int(np.flatnonzero(np.diff(t) < 0)[0]) + 1
        raise ValueError(f"times: not sorted (first decrease at observation {first})")
    if not np.issubdtype(s_raw.dtype, np.integer):
        if not (np.issubdtype(s_raw.dtype, np.floating) and np.all(s_raw == np.round(s_raw))):
            raise ValueError(f"sensor: must be integer indices, got dtype {s_raw.dtype}")
    s = s_raw.astype(np.int64)
    if n_sensors is None:
        n_sensors = int(s.max()) + 1
    if s.min() < 0 or s.max() >= n_sensors:
        raise ValueError(f"sensor: indices must lie in 0..{n_sensors - 1}, got {int(s.min())}..{int(s.max())}")
    t = t - t[0]
    if xp is np:
        return OwnershipData(t, s.astype(np.int32))
    return OwnershipData(jnp.asarray(t), jnp.asarray(s, dtype=jnp.int32))


def validate_params(theta: OwnershipParams, n_sensors: int | None = None) -> None:
    """ValueError naming the field when theta is not a valid parameter set."""
    A = np.asarray(theta.A, dtype=np.float64)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] < 2:
        raise ValueError(f"A must be square (M+1, M+1) with M >= 1, got shape {A.shape}")
    m = A.shape[0] - 1
    if n_sensors is not None and m != n_sensors:
        raise ValueError(f"A has {m} sensor rows (+1 source/sink) but the data have {n_sensors} sensors")
    if not np.all(np.isfinite(A)) or np.any(A < 0):
        raise ValueError("A must be finite and >= 0")
    rs = A.sum(1)
    if np.any(np.abs(rs - 1.0) > 1e-4):
        raise ValueError(
            f"A rows must sum to 1 (row {int(np.argmax(np.abs(rs - 1)))} sums to {rs[np.argmax(np.abs(rs - 1))]:.6g})"
        )
    for name in ("mu", "sd"):
        v = np.asarray(getattr(theta, name), dtype=np.float64)
        if v.shape != (m, m):
            raise ValueError(f"{name} must have shape ({m}, {m}), got {v.shape}")
        if not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise ValueError(f"{name} must be finite and > 0")
    ln = np.asarray(theta.ln_ssl, dtype=np.float64)
    if ln.shape != () or np.isnan(ln) or ln == np.inf:
        raise ValueError(f"ln_ssl must be a scalar in [-inf, inf), got {theta.ln_ssl!r}")


def make_params(A, mu, sd, ln_ssl, xp=jnp) -> OwnershipParams:
    """Validated theta (float64 NumPy with ``xp=np``, default-dtype JAX otherwise)."""
    if isinstance(ln_ssl, (bool, np.bool_)) or not isinstance(ln_ssl, (numbers.Real, np.ndarray, jax.Array)):
        raise ValueError(f"ln_ssl must be a real number (or -inf), got {ln_ssl!r}")
    th = OwnershipParams(
        np.asarray(A, np.float64),
        np.asarray(mu, np.float64),
        np.asarray(sd, np.float64),
        np.asarray(ln_ssl, np.float64),
    )
    validate_params(th)
    if xp is np:
        return th
    return OwnershipParams(*(jnp.asarray(x) for x in th))


def initial_params(n_sensors: int, mu0: float, sd0: float, ln_ssl: float, xp=jnp) -> OwnershipParams:
    """The EM starting point: no topology belief.

    Sensor rows of A uniform over the M + 1 destinations (every sensor, itself
    included, and SS); the SS row uniform over the M sensors (a[SS, SS] = 0, it
    is never used); every edge the same delay distribution (mu0, sd0).
    """
    m = int(n_sensors)
    if m < 1:
        raise ValueError(f"n_sensors must be >= 1, got {n_sensors}")
    A = np.full((m + 1, m + 1), 1.0 / (m + 1))
    A[m, :m] = 1.0 / m
    A[m, m] = 0.0
    return make_params(A, np.full((m, m), float(mu0)), np.full((m, m), float(sd0)), float(ln_ssl), xp=xp)


# ---------------------------------------------------------------------------------------------
# JAX
# ---------------------------------------------------------------------------------------------
def delay_logpdf(dt, mu, sd, family: str = "truncnorm"):
    """log f(dt; mu, sd), elementwise; -inf for dt < 0."""
    if family == "truncnorm":
        z = (dt - mu) / sd
        lf = -0.5 * z * z - jnp.log(sd) - _LOG_SQRT_2PI - jax.scipy.special.log_ndtr(mu / sd)
    elif family == "gamma":
        k = (mu / sd) ** 2
        scale = sd * sd / mu
        x = jnp.maximum(dt, _GAMMA_DT_FLOOR * mu)
        lf = (k - 1.0) * jnp.log(x) - x / scale - k * jnp.log(scale) - jax.scipy.special.gammaln(k)
    else:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    return jnp.where(dt < 0, -jnp.inf, lf)


class EdgeTables(NamedTuple):
    """theta pre-digested for edge scoring (everything that does not depend on dt, computed once per theta)."""

    logA: jax.Array  # (M+1, M+1)
    a_pos: jax.Array  # (M+1, M+1) bool, a_ij > 0
    mu: jax.Array  # (M, M)
    inv_sd: jax.Array  # (M, M) truncnorm: 1/sd
    c0: jax.Array  # (M, M) constant of log f
    c1: jax.Array  # (M, M) gamma: shape - 1
    c2: jax.Array  # (M, M) gamma: 1 / scale
    xfloor: jax.Array  # (M, M) gamma: dt floor
    ln_ssl: jax.Array
    pair: jax.Array  # ((M+1)^2, F) the same per (i, j) packed in rows, for one gather per edge (move_delta)


def edge_tables(theta, family: str = "truncnorm") -> EdgeTables:
    """Pre-compute the per-edge constants of log f (the truncated normal's log Phi(mu/sd), gamma's lgamma)."""
    if isinstance(theta, EdgeTables):
        return theta
    mu, sd = theta.mu, theta.sd
    zero = jnp.zeros_like(mu)
    if family == "truncnorm":
        c0 = -jnp.log(sd) - _LOG_SQRT_2PI - jax.scipy.special.log_ndtr(mu / sd)
        inv_sd, c1, c2, xf = 1.0 / sd, zero, zero, zero
    elif family == "gamma":
        k = (mu / sd) ** 2
        scale = sd * sd / mu
        c0 = -k * jnp.log(scale) - jax.scipy.special.gammaln(k)
        inv_sd, c1, c2, xf = zero, k - 1.0, 1.0 / scale, _GAMMA_DT_FLOOR * mu
    else:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    logA = jnp.log(theta.A)
    m = mu.shape[0]
    ln_ssl = jnp.asarray(theta.ln_ssl)

    def full(x):  # (M, M) -> (M+1, M+1), zeros on the SS row/column
        return jnp.zeros((m + 1, m + 1), x.dtype).at[:m, :m].set(x)

    out = logA[:, m : m + 1] + ln_ssl + logA[m : m + 1, :]  # score of i -> SS -> j at the SSL
    ok = (theta.A > 0).astype(mu.dtype)
    if family == "truncnorm":
        feats = [logA, ok, out, full(mu), full(inv_sd), full(c0)]
    else:
        feats = [logA, ok, out, full(c0), full(c1), full(c2), full(xf)]
    pair = jnp.stack([f.reshape(-1) for f in feats], axis=1)
    return EdgeTables(logA, theta.A > 0, mu, inv_sd, c0, c1, c2, xf, ln_ssl, pair)


def _lf_from_tables(tab: EdgeTables, ic, jc, dt, family):
    if family == "truncnorm":
        z = (dt - tab.mu[ic, jc]) * tab.inv_sd[ic, jc]
        lf = tab.c0[ic, jc] - 0.5 * z * z
    else:
        x = jnp.maximum(dt, tab.xfloor[ic, jc])
        lf = tab.c0[ic, jc] + tab.c1[ic, jc] * jnp.log(x) - tab.c2[ic, jc] * x
    return jnp.where(dt < 0, -jnp.inf, lf)


def edge_terms(data: OwnershipData, theta, u, v, family: str = "truncnorm"):
    """Score and kind of the edge u -> v (observation indices, -1 = enter from SS, n = leave to SS).

    ``theta`` is an ``OwnershipParams`` or its ``edge_tables``.  Returns
    ``(score, kind, i, j, dt)`` broadcast to the common shape of u and v; kind is
    one of KIND_EMPTY/START/END/DIRECT/OUTLIER, (i, j) the sensor pair (SS = M for
    the boundaries), dt the delay (0 for boundary edges).
    """
    tab = edge_tables(theta, family)
    n = data.times.shape[0]
    m = tab.logA.shape[0] - 1
    u = jnp.asarray(u)
    v = jnp.asarray(v)
    has_u = u >= 0
    has_v = v < n
    uc = jnp.clip(u, 0, n - 1)
    vc = jnp.clip(v, 0, n - 1)
    i = jnp.where(has_u, data.sensor[uc], m)
    j = jnp.where(has_v, data.sensor[vc], m)
    both = has_u & has_v
    dt = jnp.where(both, data.times[vc] - data.times[uc], 0.0)
    ic = jnp.clip(i, 0, m - 1)
    jc = jnp.clip(j, 0, m - 1)
    lf = _lf_from_tables(tab, ic, jc, dt, family)
    direct = both & tab.a_pos[i, j] & (lf >= tab.ln_ssl)
    s_direct = tab.logA[i, j] + lf
    s_out = tab.logA[i, m] + tab.ln_ssl + tab.logA[m, j]
    inner = jnp.where(direct, s_direct, s_out)
    # boundary edges: logA[i, j] is log a[s_u, SS] (v = n) or log a[SS, s_v] (u = -1) already
    score = jnp.where(both, inner, jnp.where(has_u | has_v, tab.logA[i, j], 0.0))
    kind = jnp.where(
        both,
        jnp.where(direct, KIND_DIRECT, KIND_OUTLIER),
        jnp.where(has_u, KIND_END, jnp.where(has_v, KIND_START, KIND_EMPTY)),
    )
    return score, kind, i, j, dt


def edge_score(data, theta, u, v, family: str = "truncnorm"):
    """e(u, v): the log score of edge u -> v (see ``edge_terms``)."""
    return edge_terms(data, theta, u, v, family)[0]


def _expand(x, ndim):
    return x.reshape(x.shape + (1,) * (ndim - x.ndim))


def successors(owner, n_agents: int):
    """succ (n, *chains): the next observation of the same agent (n if none); first (N, *chains) (n if none)."""
    owner = jnp.asarray(owner)
    n = owner.shape[0]
    idx = _expand(jnp.arange(n, dtype=jnp.int32), owner.ndim)
    agents = jnp.arange(n_agents, dtype=owner.dtype).reshape((-1,) + (1,) * owner.ndim)
    pos = jnp.where(owner[None] == agents, idx[None], n)  # (N, n, *chains)
    incl = jax.lax.cummin(pos, axis=1, reverse=True)
    pad = jnp.full((n_agents, 1) + owner.shape[1:], n, dtype=incl.dtype)
    nxt = jnp.concatenate([incl[:, 1:], pad], axis=1)  # exclusive: first index > j with owner a
    succ = jnp.take_along_axis(nxt, jnp.clip(owner, 0, n_agents - 1)[None], axis=0)[0]
    return succ, incl[:, 0]


def loglik(data: OwnershipData, theta: OwnershipParams, owner, n_agents: int, family: str = "truncnorm"):
    """log p(L, O | theta) for owner (n, *chains) -> (*chains,)."""
    owner = jnp.asarray(owner)
    n = owner.shape[0]
    succ, first = successors(owner, n_agents)
    idx = _expand(jnp.arange(n, dtype=jnp.int32), owner.ndim)
    u = jnp.concatenate([jnp.broadcast_to(idx, owner.shape), jnp.full(first.shape, -1, jnp.int32)])
    v = jnp.concatenate([succ, first])
    return edge_score(data, theta, u, v, family).sum(0)


def neighbours(owner, k, n_agents: int):
    """prev, next (N, *chains): each agent's last observation before k (-1) and first after k (n), k excluded."""
    owner = jnp.asarray(owner)
    n = owner.shape[0]
    idx = _expand(jnp.arange(n, dtype=jnp.int32), owner.ndim)
    agents = jnp.arange(n_agents, dtype=owner.dtype).reshape((-1,) + (1,) * owner.ndim)
    mine = owner[None] == agents
    prev = jnp.max(jnp.where(mine & (idx < k)[None], idx[None], -1), axis=1)
    nxt = jnp.min(jnp.where(mine & (idx > k)[None], idx[None], n), axis=1)
    return prev, nxt


def _endpoint_edges(data, tab: EdgeTables, ends, ui, vi, family):
    """Scores of the edges (ends[ui[e]] -> ends[vi[e]]), ends (E, ...) observation indices (-1 / n = SS).

    The distinct endpoints are gathered once and each edge reads one packed
    row of ``EdgeTables.pair``; the rules are those of ``edge_terms``.
    """
    n = data.times.shape[0]
    m = tab.logA.shape[0] - 1
    has = (ends >= 0) & (ends < n)
    ec = jnp.clip(ends, 0, n - 1)
    sen = jnp.where(has, data.sensor[ec], m)
    tim = data.times[ec]
    ui, vi = np.asarray(ui), np.asarray(vi)
    hu, hv = has[ui], has[vi]
    both = hu & hv
    row = tab.pair[sen[ui] * (m + 1) + sen[vi]]  # (n_edges, ..., F)
    dt = jnp.where(both, tim[vi] - tim[ui], 0.0)
    logA, ok, out = row[..., 0], row[..., 1], row[..., 2]
    if family == "truncnorm":
        z = (dt - row[..., 3]) * row[..., 4]
        lf = row[..., 5] - 0.5 * z * z
    else:
        x = jnp.maximum(dt, row[..., 6])
        lf = row[..., 3] + row[..., 4] * jnp.log(x) - row[..., 5] * x
    lf = jnp.where(dt < 0, -jnp.inf, lf)
    direct = both & (ok > 0) & (lf >= tab.ln_ssl)
    return jnp.where(both, jnp.where(direct, logA + lf, out), jnp.where(hu | hv, logA, 0.0))


def move_delta(data, theta, k, p_y, n_y, p_x, n_x, family: str = "truncnorm"):
    """Change of log p(L, O | theta) when observation k moves from agent y (neighbours p_y, n_y) to x (p_x, n_x).

    The sampler's inner loop (see ``_endpoint_edges``).
    """
    tab = edge_tables(theta, family)
    ends = jnp.stack(jnp.broadcast_arrays(*(jnp.asarray(a, jnp.int32) for a in (k, p_y, n_y, p_x, n_x))))
    # (p_y,k) (k,n_y) (p_y,n_y) (p_x,k) (k,n_x) (p_x,n_x)
    e = _endpoint_edges(data, tab, ends, [1, 0, 1, 3, 0, 3], [0, 2, 2, 0, 4, 4], family)
    return (-e[0] - e[1] + e[2]) + (e[3] + e[4] - e[5])


def swap_delta(data, theta, p_x, f_x, p_y, f_y, family: str = "truncnorm"):
    """Change of log p(L, O | theta) when agents x and y exchange their trajectory tails after a cut.

    p_a: agent a's last observation before the cut (-1 if none); f_a: its first
    after the cut (n if none).  Only the two edges across the cut change:
    e(p_x, f_y) + e(p_y, f_x) - e(p_x, f_x) - e(p_y, f_y).
    """
    tab = edge_tables(theta, family)
    ends = jnp.stack(jnp.broadcast_arrays(*(jnp.asarray(a, jnp.int32) for a in (p_x, f_x, p_y, f_y))))
    e = _endpoint_edges(data, tab, ends, [0, 2, 0, 2], [3, 1, 1, 3], family)
    return (e[0] + e[1]) - (e[2] + e[3])


def local_delta(data, theta, owner, k, x, n_agents: int, family: str = "truncnorm"):
    """Change of the log likelihood when observation k is reassigned to agent x (chains broadcast).

    0 where x already owns k.
    """
    owner = jnp.asarray(owner)
    prev, nxt = neighbours(owner, k, n_agents)
    y = owner[k]
    x = jnp.broadcast_to(jnp.asarray(x, owner.dtype), y.shape)

    def pick(tab, a):
        return jnp.take_along_axis(tab, a[None], axis=0)[0]

    kk = jnp.broadcast_to(jnp.asarray(k, jnp.int32), y.shape)
    d = move_delta(data, theta, kk, pick(prev, y), pick(nxt, y), pick(prev, x), pick(nxt, x), family)
    return jnp.where(x == y, 0.0, d)
