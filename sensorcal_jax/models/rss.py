"""Received signal strength with a self-calibrated channel (thesis Ch.6 on real radios): the log density.

Reading k of the directed link i -> j, in dB (Patwari et al. 2003's log-normal shadowing):

    y_k = P0 + t_i + r_j - 10 n log10(d_ij / 1 m) + X_k

The channel (P0, n, sigma) is unknown and sampled with the positions.  A :class:`RSSVariant` says how the
shadowing X is built, each option a flag:

* ``shared``: the two directions of a link share part of it, X_k = S_ij + e_k with S_ij = S_ji of variance
  rho sigma^2 and e_k of variance (1 - rho) sigma^2 (total sd sigma, the directions correlated by rho); the
  *group* of a reading is then its undirected pair.  Without it the group is the directed link.  Either way
  several readings of one group (channels, repeated samples) are repeats of the group's shadowing, not
  independent evidence: a group's readings are jointly Gaussian with covariance
  (1 - rho) sigma^2 I + rho sigma^2 J.  rho is a parameter only where some group has two readings.
* ``gains``: a transmit offset t_i and a receive offset r_i per radio, N(0, gain_sd^2) each.
* ``tails="student"``: a group's residual vector is multivariate Student-t (the Gaussian scaled by
  sqrt(lambda), lambda ~ InvGamma(nu/2, nu/2) per group): multipath outliers; nu is sampled.

A group's log likelihood needs only its readings' statistics per direction (count m, mean, squared deviations
W): with residual mean rbar over its m readings and W the squared deviations of the residuals from rbar,
log det Sigma = (m - 1) log se2 + log(se2 + m ss2) and the quadratic form is W / se2 + m rbar^2 /
(se2 + m ss2) (se2 = (1 - rho) sigma^2, ss2 = rho sigma^2); the exact reference evaluates every group's
readings with scipy's multivariate normal / t (:mod:`sensorcal_jax.models.rss_reference`).

Priors (:class:`RSSPrior`, weak and documented): P0 flat on [-150, 50] dB, n uniform on [1.5, 6], sigma
uniform on [1, 15] dB, rho uniform on [0, 0.95], nu log-uniform on [2, 100], gains N(0, 2^2) dB; the unknown
nodes uniform over the problem's prior box.  The sampler works in unconstrained coordinates z (P0 itself,
the bounded ones through a logistic map), the priors' densities taken with respect to z.

Layout for the MCMC core: the positions (N, 2, *chains) and the channel z (K, *chains) are one core position
``(N + ceil(K / 2), 2, *chains)`` (:func:`pack`), the channel in the trailing *channel sites*, so the core's
single-site sweep (over the node sites) and block moves (over the channel coordinates) run unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "RSSVariant",
    "VARIANTS",
    "RSSPrior",
    "ChannelLayout",
    "RSSData",
    "build_rss_data",
    "channel_values",
    "channel_logprior",
    "channel_to_z",
    "group_loglik",
    "pack",
    "unpack",
    "logdensity",
    "local_delta",
    "make_local_delta",
]

LN10 = math.log(10.0)
_EPS_D = 1e-3  # distance smoothing, as models.range
TAILS = ("gaussian", "student")


@dataclass(frozen=True)
class RSSVariant:
    """Which shadowing model: ``shared`` by the two directions, per-radio ``gains``, ``tails``."""

    shared: bool = True
    gains: bool = False
    tails: str = "gaussian"

    def __post_init__(self):
        if self.tails not in TAILS:
            raise ValueError(f"RSS variant: tails must be one of {TAILS}, got {self.tails!r}")
        for k in ("shared", "gains"):
            if not isinstance(getattr(self, k), (bool, np.bool_)):
                raise ValueError(f"RSS variant: {k} must be true or false, got {getattr(self, k)!r}")

    @property
    def name(self) -> str:
        parts = ["shared" if self.shared else "directed"]
        if self.gains:
            parts.append("gains")
        parts.append(self.tails)
        return "+".join(parts)

    @classmethod
    def from_name(cls, name: str) -> RSSVariant:
        for v in VARIANTS:
            if v.name == name:
                return v
        raise ValueError(f"RSS variant: unknown name {name!r}; one of {[v.name for v in VARIANTS]}")


#: every variant, in the order the evidence table lists them
VARIANTS = tuple(RSSVariant(s, g, t) for s in (False, True) for g in (False, True) for t in TAILS)


@dataclass(frozen=True)
class RSSPrior:
    """The channel's priors: (lo, hi) boxes for P0 (flat), n, sigma, rho (uniform), nu (log-uniform); gain sd."""

    p0: tuple = (-150.0, 50.0)
    n: tuple = (1.5, 6.0)
    sigma: tuple = (1.0, 15.0)
    rho: tuple = (0.0, 0.95)
    nu: tuple = (2.0, 100.0)
    gain_sd: float = 2.0

    def __post_init__(self):
        for k in ("p0", "n", "sigma", "rho", "nu"):
            lo, hi = getattr(self, k)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"RSS prior {k}: need finite lo < hi, got {getattr(self, k)!r}")
        if self.sigma[0] <= 0 or self.nu[0] <= 0 or self.n[0] <= 0 or self.rho[0] < 0 or self.rho[1] >= 1:
            raise ValueError("RSS prior: sigma, nu, n must be > 0 and rho within [0, 1)")
        if not self.gain_sd > 0:
            raise ValueError(f"RSS prior gain_sd must be > 0, got {self.gain_sd!r}")


@dataclass(frozen=True)
class ChannelLayout:
    """Where each channel parameter sits in z: p0, n, sigma, [rho], [nu], [t (N), r (N)]."""

    n_nodes: int
    variant: RSSVariant
    rho_active: bool

    @property
    def names(self) -> tuple:
        out = ["p0", "n", "sigma"]
        if self.rho_active:
            out.append("rho")
        if self.variant.tails == "student":
            out.append("nu")
        return tuple(out)

    @property
    def gain_offset(self) -> int:
        return len(self.names)

    @property
    def size(self) -> int:
        return self.gain_offset + (2 * self.n_nodes if self.variant.gains else 0)

    @property
    def n_sites(self) -> int:
        """Channel sites of the packed core position (two coordinates each)."""
        return (self.size + 1) // 2


class RSSData(NamedTuple):
    """Per-group statistics, direction a = gi -> gj and b = gj -> gi (b empty for directed groups); one padding
    group at the end (m = 0).  node_groups (N, K): the groups each node is in, padded with the padding group."""

    gi: jax.Array
    gj: jax.Array
    m_a: jax.Array
    ybar_a: jax.Array
    w_a: jax.Array
    m_b: jax.Array
    ybar_b: jax.Array
    w_b: jax.Array
    node_groups: jax.Array
    lower: jax.Array  # (N, 2) prior box per node (anchors: their position)
    upper: jax.Array
    fixed: jax.Array  # (N,) bool: anchors


def _stats(keys, y, n_groups):
    m = np.bincount(keys, minlength=n_groups).astype(float)
    s = np.bincount(keys, weights=y, minlength=n_groups).astype(float)
    mean = np.divide(s, m, out=np.zeros_like(s), where=m > 0)
    w = np.bincount(keys, weights=(y - mean[keys]) ** 2, minlength=n_groups).astype(float)
    return m, mean, w


def build_rss_data(tx, rx, rss_db, n_nodes: int, shared: bool, lower, upper, fixed) -> tuple[RSSData, bool]:
    """The groups' statistics (float32) from the readings, and whether rho is identified (some group has two
    readings).  lower / upper (N, 2): the prior box per node (a fixed node's is its position)."""
    tx, rx, y = np.asarray(tx, np.int64), np.asarray(rx, np.int64), np.asarray(rss_db, float)
    if shared:
        a, b = np.minimum(tx, rx), np.maximum(tx, rx)
    else:
        a, b = tx, rx
    pair_key = a * n_nodes + b
    uniq, key = np.unique(pair_key, return_inverse=True)
    G = len(uniq)
    gi, gj = uniq // n_nodes, uniq % n_nodes
    forward = tx == gi[key]  # direction a (gi -> gj)
    ma, ya, wa = _stats(key[forward], y[forward], G)
    mb, yb, wb = _stats(key[~forward], y[~forward], G)
    rho_active = bool(np.max(ma + mb, initial=0) >= 2)
    members = [[] for _ in range(n_nodes)]
    for g, (i, j) in enumerate(zip(gi, gj)):
        members[i].append(g)
        members[j].append(g)
    K = max(1, max(len(m) for m in members))
    table = np.full((n_nodes, K), G, np.int64)
    for i, mem in enumerate(members):
        table[i, : len(mem)] = mem
    pad = lambda v, fill=0.0: np.append(v, fill)
    f32 = lambda v: jnp.asarray(v, jnp.float32)
    data = RSSData(
        jnp.asarray(pad(gi, 0), jnp.int32),
        jnp.asarray(pad(gj, 0), jnp.int32),
        f32(pad(ma)),
        f32(pad(ya)),
        f32(pad(wa)),
        f32(pad(mb)),
        f32(pad(yb)),
        f32(pad(wb)),
        jnp.asarray(table, jnp.int32),
        f32(lower),
        f32(upper),
        jnp.asarray(fixed, bool),
    )
    return data, rho_active


# -- the channel in unconstrained coordinates ---------------------------------------------------------------


def _bounded(u, box, xp):
    lo, hi = box
    return lo + (hi - lo) / (1.0 + xp.exp(-u))


def _log_logistic_density(u, xp):
    """log of d sigmoid(u) / du: a uniform prior on a bounded parameter, as a density of its logit u."""
    return -xp.logaddexp(0.0, -u) - xp.logaddexp(0.0, u)


def channel_values(z, layout: ChannelLayout, prior: RSSPrior, xp=jnp) -> dict:
    """The channel's parameters from z (K, *chains): p0, n, sigma, rho (0 when not a parameter), nu (inf for
    Gaussian tails), t and r (N, *chains; zeros without gains)."""
    names = layout.names
    out = {"p0": z[0], "n": _bounded(z[1], prior.n, xp), "sigma": _bounded(z[2], prior.sigma, xp)}
    zero = 0.0 * z[0]
    out["rho"] = _bounded(z[names.index("rho")], prior.rho, xp) if "rho" in names else zero
    if "nu" in names:
        lo, hi = math.log(prior.nu[0]), math.log(prior.nu[1])
        out["nu"] = xp.exp(_bounded(z[names.index("nu")], (lo, hi), xp))
    else:
        out["nu"] = zero + np.inf
    N, g = layout.n_nodes, layout.gain_offset
    if layout.variant.gains:
        out["t"], out["r"] = z[g : g + N], z[g + N : g + 2 * N]
    else:
        out["t"] = out["r"] = xp.zeros((N,) + tuple(z.shape[1:]), dtype=z.dtype)
    return out


def channel_logprior(z, layout: ChannelLayout, prior: RSSPrior, xp=jnp):
    """log prior density of z (K, *chains) -> (*chains,)."""
    names = layout.names
    lo, hi = prior.p0
    lp = xp.where((z[0] >= lo) & (z[0] <= hi), -math.log(hi - lo), -np.inf)
    for k in range(1, len(names)):
        lp = lp + _log_logistic_density(z[k], xp)
    if layout.variant.gains:
        g = z[layout.gain_offset :]
        s = prior.gain_sd
        lp = lp + xp.sum(-0.5 * (g / s) ** 2 - math.log(s) - 0.5 * math.log(2 * math.pi), axis=0)
    return lp


def _logit(v, box):
    lo, hi = box
    p = np.clip((np.asarray(v, float) - lo) / (hi - lo), 1e-6, 1 - 1e-6)
    return np.log(p) - np.log1p(-p)


def channel_to_z(values: dict, layout: ChannelLayout, prior: RSSPrior) -> np.ndarray:
    """The inverse of :func:`channel_values` (values outside a prior box are clipped into it)."""
    z = [float(np.clip(values["p0"], *prior.p0)), _logit(values["n"], prior.n), _logit(values["sigma"], prior.sigma)]
    if layout.rho_active:
        z.append(_logit(values.get("rho", 0.3), prior.rho))
    if layout.variant.tails == "student":
        z.append(_logit(math.log(values.get("nu", 10.0)), (math.log(prior.nu[0]), math.log(prior.nu[1]))))
    z = np.asarray(z, float)
    if layout.variant.gains:
        N = layout.n_nodes
        t = np.asarray(values.get("t", np.zeros(N)), float)
        r = np.asarray(values.get("r", np.zeros(N)), float)
        z = np.concatenate([z, t, r])
    return z


# -- the groups' likelihood ---------------------------------------------------------------------------------


def _gaussian_or_t(m, logdet, q, nu, student: bool, xp):
    if not student:
        return -0.5 * (m * math.log(2 * math.pi) + logdet + q)
    lgamma = jax.scipy.special.gammaln if xp is jnp else __import__("scipy.special").special.gammaln
    return (
        lgamma(0.5 * (nu + m))
        - lgamma(0.5 * nu)
        - 0.5 * m * xp.log(nu * math.pi)
        - 0.5 * logdet
        - 0.5 * (nu + m) * xp.log1p(q / nu)
    )


def _one_group(m, res_sum, w, se2, ss2, nu, student, xp):
    """Log likelihood of a group of m readings from its residual sum and within squared deviations."""
    ms = xp.maximum(m, 1.0)
    v = se2 + ms * ss2
    logdet = (ms - 1.0) * xp.log(se2) + xp.log(v)
    q = w / se2 + res_sum * res_sum / (ms * v)
    return xp.where(m > 0, _gaussian_or_t(ms, logdet, q, nu, student, xp), 0.0)


def group_loglik(d, ch: dict, data_stats, gi, gj, variant: RSSVariant, xp=jnp):
    """Log likelihood of each group at distances d (G, *chains) for the channel values ch (broadcast over the
    trailing chain axes).  data_stats: (m_a, ybar_a, w_a, m_b, ybar_b, w_b), each (G,)."""
    m_a, ya, wa, m_b, yb, wb = (s.reshape(s.shape + (1,) * (d.ndim - 1)) for s in data_stats)
    base = ch["p0"] - 10.0 * ch["n"] * xp.log10(d)
    ra = ya - (base + ch["t"][gi] + ch["r"][gj])  # direction a's mean residual
    rb = yb - (base + ch["t"][gj] + ch["r"][gi])
    s2 = ch["sigma"] ** 2
    ss2, se2 = ch["rho"] * s2, (1.0 - ch["rho"]) * s2
    student = variant.tails == "student"
    if not variant.shared:  # group = directed link: direction b is empty
        return _one_group(m_a, m_a * ra, wa, se2, ss2, ch["nu"], student, xp)
    m = m_a + m_b
    rsum = m_a * ra + m_b * rb
    rbar = rsum / xp.maximum(m, 1.0)
    w = wa + wb + m_a * (ra - rbar) ** 2 + m_b * (rb - rbar) ** 2
    return _one_group(m, rsum, w, se2, ss2, ch["nu"], student, xp)


# -- the core's layout and the log density ------------------------------------------------------------------


def pack(x, z):
    """(N, 2, *C) positions and (K, *C) channel -> the core position (N + ceil(K / 2), 2, *C)."""
    K = z.shape[0]
    if K % 2:
        z = jnp.concatenate([z, jnp.zeros((1,) + z.shape[1:], z.dtype)])
    return jnp.concatenate([x, z.reshape((-1, 2) + z.shape[1:])], axis=0)


def unpack(position, layout: ChannelLayout):
    """The inverse of :func:`pack`: (positions (N, 2, *C), z (K, *C))."""
    N = layout.n_nodes
    z = position[N:].reshape((-1,) + position.shape[2:])[: layout.size]
    return position[:N], z


def _distance(xi, xj):
    return jnp.sqrt(jnp.sum((xi - xj) ** 2, axis=1) + _EPS_D**2)


def _box_logprior(x, lower, upper, fixed):
    """0 inside the box (fixed nodes: always, they never move), -inf outside; (N, 2, *C) -> (*C,)."""
    ex = (1,) * (x.ndim - 2)
    lo, hi = lower.reshape(lower.shape + ex), upper.reshape(upper.shape + ex)
    inside = jnp.all((x >= lo) & (x <= hi), axis=1) | fixed.reshape(fixed.shape + ex)
    return jnp.where(jnp.all(inside, axis=0), 0.0, -jnp.inf)


def _stats_of(data: RSSData, idx=None):
    s = (data.m_a, data.ybar_a, data.w_a, data.m_b, data.ybar_b, data.w_b)
    return s if idx is None else tuple(v[idx] for v in s)


def logdensity(position, data: RSSData, layout: ChannelLayout, prior: RSSPrior):
    """log p(x, channel | readings) up to a constant, for the packed core position -> (*chains,)."""
    x, z = unpack(position, layout)
    ch = channel_values(z, layout, prior)
    d = _distance(x[data.gi], x[data.gj])
    ll = group_loglik(d, ch, _stats_of(data), data.gi, data.gj, layout.variant)
    return (
        jnp.sum(ll, axis=0) + channel_logprior(z, layout, prior) + _box_logprior(x, data.lower, data.upper, data.fixed)
    )


def local_delta(position, site, new, data: RSSData, layout: ChannelLayout, prior: RSSPrior):
    """log density change when node ``site`` moves to ``new`` (2, *C): its groups only, O(its links)."""
    x, z = unpack(position, layout)
    ch = channel_values(z, layout, prior)
    g = data.node_groups[site]  # (K,)
    gi, gj = data.gi[g], data.gj[g]
    other = jnp.where(gi == site, gj, gi)
    xo = x[other]  # (K, 2, *C)
    d_old = _distance(x[site][None], xo)
    d_new = _distance(new[None], xo)
    stats = _stats_of(data, g)
    ll = lambda d: group_loglik(d, ch, stats, gi, gj, layout.variant)
    delta = jnp.sum(ll(d_new) - ll(d_old), axis=0)
    ex = (1,) * (new.ndim - 1)
    inside = jnp.all((new >= data.lower[site].reshape((2,) + ex)) & (new <= data.upper[site].reshape((2,) + ex)), 0)
    return jnp.where(inside, delta, -jnp.inf)


def make_local_delta(data: RSSData, layout: ChannelLayout, prior: RSSPrior):
    """``local_delta(position, site, new)`` for the core's single-site sweep."""
    return lambda position, site, new: local_delta(position, site, new, data, layout, prior)
