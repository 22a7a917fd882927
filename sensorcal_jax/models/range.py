"""Network-pose log density from inter-sensor ranges (thesis Ch.6, Eq. 6.2).

    log p(X | R, L) = sum over measured (i -> j) of log p(r_ij | d_ij(X), L)
                    + sum over unmeasured (i -> j) of log P(no reading | d_ij)   [optional]
                    + log prior(X)   (uniform over a box per node; -inf outside)

Data conventions
----------------
``ranges`` is N x N, ``ranges[i, j]`` the distance node i measured to node j,
NaN where there is none.  Two kinds of data sets:

* *directional* (the thesis' simulator: every sensor measures its neighbours
  itself): ``r_ij`` and ``r_ji`` are two independent readings and both count.
* *symmetric* (one reading per pair, stored in both entries): each pair counts
  once.  Counting a symmetric matrix as directional would double every
  measurement's information and make the posterior overconfident, so the
  loader refuses an asymmetric matrix unless it is declared directional.

Measurement models (``MeasurementModel``: gaussian_sqrt, gaussian_const,
gaussian_prop, lognormal) are defined in :mod:`sensorcal_jax.models.measurement`,
one object per kind; this module only sums their pair terms.

Negative information (``max_range`` with ``negative_information=True``): an
unmeasured directed pair scores log P(no reading | d) =
log sigmoid((d - max_range) / width), a soft step that says "probably farther
than max_range".

The model is stored as padded neighbour lists (N x K), so the local term of one
node costs O(K) = O(neighbours), not O(N^2).  ``build_range_data`` builds them
from the N x N matrix (the NumPy reference); ``build_range_data_coo`` from the
readings as COO (``RangeProblem.readings_coo()``) in O(M log M) for M readings,
with no N x N array, giving the same ``RangeData`` exactly.  ``numpy_logdensity`` is a plain
dense NumPy oracle of the same density.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .measurement import RANGE_KINDS as KINDS  # range data: the distance kinds (not rss)
from .measurement import MeasurementModel
from .range_data import (
    PairStatistics,
    RangeData,
    build_range_data,
    build_range_data_coo,
    data_terms,
    negative_weights,
    observation_weights,
    pair_statistics,
)

__all__ = [
    "KINDS",
    "MeasurementModel",
    "pair_potential",
    "censored_potential",
    "data_terms",
    "negative_weights",
    "RangeData",
    "PairStatistics",
    "pair_statistics",
    "build_range_data",
    "build_range_data_coo",
    "logdensity",
    "local_delta",
    "make_local_delta",
    "numpy_logdensity",
    "numpy_local_delta",
    "observation_weights",
]

_EPS_D = 1e-3  # distance smoothing: d = sqrt(dx^2 + dy^2 + eps^2)


ALL_TERMS = (True, True)  # (censored readings, negative information): evaluate both


def _dists(xi, xj):
    """Smoothed distances from xi (2, *chains) to each row of xj (K, 2, *chains) -> (K, *chains)."""
    diff = xj - xi[None]
    return jnp.sqrt(jnp.sum(diff * diff, axis=1) + _EPS_D**2)


def censored_potential(model: MeasurementModel, d, count, xp=jnp):
    """count * log P(r_raw <= 0 | d): readings truncated to 0 (0 for kinds without censoring)."""
    return model.censored_loglik(d, count, xp)


def pair_potential(model: MeasurementModel, d, w, rbar, q, lsum, neg, max_range, neg_width, negative=True, xp=jnp):
    """Sum of log p over the uncensored readings of a pair at distance d (plus negative information)."""
    out = model.pair_loglik(d, w, rbar, q, lsum, xp)
    if negative:
        z = (d - max_range) / neg_width
        lsig = jax.nn.log_sigmoid(z) if xp is jnp else -np.logaddexp(0.0, -z)
        out = out + xp.where(neg > 0, neg * lsig, 0.0)
    return out


def slot_potential(model: MeasurementModel, data, d, gather, negative=True):
    """:func:`pair_potential` of neighbour slots at distances ``d``: ``gather(table)`` picks the slots' rows of
    ``data``'s per-slot tables (w, rbar, q, lsum, neg), shaped to broadcast against ``d``."""
    g = gather
    return pair_potential(
        model,
        d,
        g(data.w),
        g(data.rbar),
        g(data.q),
        g(data.lsum),
        g(data.neg),
        data.max_range,
        data.neg_width,
        negative,
    )


def _in_box(x, lo, hi):
    """x: (2, *chains); lo, hi: (2,) -> (*chains,) bool."""
    sh = (2,) + (1,) * (x.ndim - 1)
    return jnp.all((x >= lo.reshape(sh)) & (x <= hi.reshape(sh)), axis=0)


def _row_terms(model, data, i, xi, position, active, terms):
    """Sum over node i's neighbour slots of the pair potentials, node i at xi (2, *chains)."""
    nb = data.nbr[i]
    d = _dists(xi, position[nb])  # (K, *chains)
    sh = (-1,) + (1,) * (d.ndim - 1)
    g = lambda a: a[i].reshape(sh)
    phi = slot_potential(model, data, d, g, terms[1])
    if active is not None:
        phi = jnp.maximum(active[i], active[nb]).astype(phi.dtype).reshape(sh) * phi
    out = jnp.sum(phi, axis=0)
    if terms[0]:
        cn = data.cnbr[i]
        dc = _dists(xi, position[cn])
        psi = censored_potential(model, dc, data.ccount[i].reshape(sh))
        if active is not None:
            psi = jnp.maximum(active[i], active[cn]).astype(psi.dtype).reshape(sh) * psi
        out = out + jnp.sum(psi, axis=0)
    return out


def local_delta(model: MeasurementModel, data: RangeData, position, i, new, active=None, terms=ALL_TERMS):
    """log pi(X with node i at ``new``) - log pi(X), in O(K).

    position: (N, 2, *chains); new: (2, *chains); active: (N,) 0/1 node activity
    (a pair's data count when either end is active; None = all active).
    terms: static (censored, negative) flags; leave at ALL_TERMS unless you know
    the data set has none of them (``data_terms``).
    """
    delta = _row_terms(model, data, i, new, position, active, terms) - _row_terms(
        model, data, i, position[i], position, active, terms
    )
    ok = _in_box(new, data.lower[i], data.upper[i])
    return jnp.where(ok, delta, -jnp.inf)


def make_local_delta(model, data, active=None, terms=ALL_TERMS):
    """Close over model and data: the ``local_delta(position, site, new)`` the kernel wants."""
    return lambda position, i, new: local_delta(model, data, position, i, new, active, terms)


def logdensity(model: MeasurementModel, data: RangeData, position, active=None, terms=ALL_TERMS):
    """Full log density (up to a constant) for position (N, 2, *chains)."""
    n = position.shape[0]

    def row(i):
        return _row_terms(model, data, i, position[i], position, active, terms)

    total = 0.5 * jnp.sum(jax.vmap(row)(jnp.arange(n)), axis=0)
    inside = jax.vmap(lambda x, lo, hi: _in_box(x, lo, hi))(position, data.lower, data.upper)
    return jnp.where(jnp.all(inside, axis=0), total, -jnp.inf)


# ---------------------------------------------------------------------------
# Plain NumPy oracle (dense, O(N^2)); used by the tests and the benchmark baseline.
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _DenseOptions:
    """The keyword options of the NumPy oracles (a TypeError names an unknown one)."""

    directional: bool = True
    lower: object = None
    upper: object = None
    active: object = None
    max_range: float | None = None
    negative_information: bool = False
    neg_width: float = 1.0


def _dense_inputs(X, ranges, o: _DenseOptions):
    """(X, ranges, n, reading weights, node activity) as float arrays for the oracles."""
    X = np.asarray(X, float)
    ranges = np.asarray(ranges, float)
    n = X.shape[0]
    act = np.ones(n) if o.active is None else np.asarray(o.active, float)
    return X, ranges, n, observation_weights(ranges, o.directional), act


def numpy_logdensity(model, X, ranges, **options):
    """Dense reference of :func:`logdensity` for one configuration X (N, 2).

    ``options`` (keyword-only): ``directional`` (True), ``lower``, ``upper`` (the box prior; None: none),
    ``active`` (node activity; None: all active), ``max_range``, ``negative_information`` (False) and
    ``neg_width`` (1.0)."""
    o = _DenseOptions(**options)
    directional, max_range, neg_width = o.directional, o.max_range, o.neg_width
    X, ranges, n, w, act = _dense_inputs(X, ranges, o)
    total = 0.0
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            a = max(act[i], act[j])
            if a == 0:
                continue
            d = math.sqrt(float(np.sum((X[i] - X[j]) ** 2)) + _EPS_D**2)
            if w[i, j] > 0:
                total += float(model.logpdf(np.float64(ranges[i, j]), np.float64(d), xp=np))
            elif o.negative_information and not np.isfinite(ranges[i, j]):
                counts = directional or (i < j and not np.isfinite(ranges[j, i]))
                if counts:
                    z = (d - max_range) / neg_width
                    total += -math.log1p(math.exp(-z)) if z > -30 else z
    if o.lower is not None:
        if np.any(X < o.lower) or np.any(X > o.upper):
            return -np.inf
    return total


def numpy_local_delta(model, X, i, new, ranges, **options):
    """Reference local delta computed in O(N) from the dense matrix for one chain (``options``: those of
    :func:`numpy_logdensity`)."""
    o = _DenseOptions(**options)
    directional, max_range, neg_width, lower, upper = o.directional, o.max_range, o.neg_width, o.lower, o.upper
    X, ranges, n, w, act = _dense_inputs(X, ranges, o)
    if lower is not None and (np.any(new < lower[i]) or np.any(new > upper[i])):
        return -np.inf
    others = np.array([j for j in range(n) if j != i])
    a = np.maximum(act[i], act[others])

    def terms(xi):
        d = np.sqrt(np.sum((X[others] - xi) ** 2, axis=1) + _EPS_D**2)
        r_out = np.where(np.isfinite(ranges[i, others]), ranges[i, others], 1.0)
        r_in = np.where(np.isfinite(ranges[others, i]), ranges[others, i], 1.0)
        t = w[i, others] * model.logpdf(r_out, d, xp=np) + w[others, i] * model.logpdf(r_in, d, xp=np)
        if o.negative_information:
            unm_out = ~np.isfinite(ranges[i, others])
            unm_in = ~np.isfinite(ranges[others, i])
            if directional:
                nw = unm_out.astype(float) + unm_in.astype(float)
            else:
                nw = (unm_out & unm_in).astype(float)
            z = (d - max_range) / neg_width
            t = t + nw * (-np.logaddexp(0.0, -z))
        return np.sum(a * t)

    return float(terms(np.asarray(new, float)) - terms(X[i]))
