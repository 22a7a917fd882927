"""The range data of :mod:`.range` (thesis Ch.6): the padded neighbour-list form ``RangeData`` and its
builders, from the N x N matrix (``build_range_data``, the NumPy reference) or from the readings as COO
(``build_range_data_coo``, O(M log M), no N x N array, the same ``RangeData`` exactly), with the reading
weights and per-pair sufficient statistics they use.  Re-exported by :mod:`.range`."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "RangeData",
    "PairStatistics",
    "observation_weights",
    "negative_weights",
    "pair_statistics",
    "build_range_data",
    "build_range_data_coo",
    "data_terms",
]


class RangeData(NamedTuple):
    """Padded neighbour-list form of a range data set (a pytree; stack it for batches).

        Row i, slot k describes the unordered pair (i, j = nbr[i, k]) by sufficient
        statistics of all readings of that pair that count (r_ij and/or r_ji):

          w    number of uncensored readings        rbar  their mean (Gaussian models;
          q    sum of squared deviations from rbar        for lognormal, of log r)
          lsum sum of log r (lognormal constant)    neg   number of unmeasured directions
                                                          carrying negative information

    Censored readings (r = 0) are rare and cost a log Phi each, so they sit in a
    second, short padded list (cnbr, ccount: N x Kc) evaluated only when present.

        so that sum_readings log p(r | d) = phi(d; stats) is a function of the one
        distance d, evaluated once per pair with no float32 cancellation
        (sum w (r - d)^2 = w (rbar - d)^2 + q).  The same pair appears in row i and
        row j with the same statistics: the full density is half the sum over rows,
        the local term of node i is the sum over row i.
    """

    nbr: jax.Array  # (N, K) int32 (padding slots point at i itself, all weights 0)
    w: jax.Array  # (N, K)
    rbar: jax.Array
    q: jax.Array
    lsum: jax.Array
    neg: jax.Array
    cnbr: jax.Array  # (N, Kc) int32 partners with censored readings
    ccount: jax.Array  # (N, Kc) number of censored readings of that pair
    lower: jax.Array  # (N, 2) box prior
    upper: jax.Array  # (N, 2)
    coord_mask: jax.Array  # (N, 2) which coordinates may move
    fixed: jax.Array  # (N,) bool: beacons / frame-fixed nodes, never proposed
    max_range: jax.Array  # scalar
    neg_width: jax.Array  # scalar


def observation_weights(ranges: np.ndarray, directional: bool) -> np.ndarray:
    """(N, N) 0/1: which entries of ``ranges`` count as independent readings."""
    meas = np.isfinite(ranges)
    np.fill_diagonal(meas, False)
    if not directional:
        # one reading per pair: keep the upper-triangle entry, or the lower one if
        # only that is present.
        upper = np.triu(meas, 1)
        lower_only = np.tril(meas, -1) & ~upper.T
        meas = upper | lower_only
    return meas.astype(float)


def negative_weights(ranges: np.ndarray, directional: bool) -> np.ndarray:
    """(N, N) 0/1: unmeasured directed entries that carry negative information."""
    unmeasured = ~np.isfinite(ranges)
    np.fill_diagonal(unmeasured, False)
    if directional:
        return unmeasured.astype(float)
    return np.triu(unmeasured & unmeasured.T, 1).astype(float)


class PairStatistics(NamedTuple):
    """Dense (N, N) sufficient statistics of the readings of each pair (symmetric in i, j)."""

    w: np.ndarray  # number of uncensored readings
    rbar: np.ndarray  # their mean (of log r for log readings)
    q: np.ndarray  # sum of squared deviations from rbar
    lsum: np.ndarray  # sum of log r (log readings; else 0)
    cens: np.ndarray  # number of censored readings (r = 0; never for log readings)


def pair_statistics(ranges: np.ndarray, directional: bool = True, log_readings: bool = False) -> PairStatistics:
    """The pair statistics of a validated N x N range matrix; ``log_readings`` takes them of log r."""
    ranges = np.asarray(ranges, float)
    wdir = observation_weights(ranges, directional)
    r0 = np.where(wdir > 0, ranges, np.nan)
    zero = (wdir > 0) & (np.nan_to_num(r0, nan=1.0) <= 0)
    if log_readings and np.any(zero):
        i, j = np.argwhere(zero)[0]
        raise ValueError(f"ranges: reading [{i}, {j}] is 0, impossible under the lognormal model")
    cens_dir = (zero & (not log_readings)).astype(float)
    unc_b = (wdir > 0) & (cens_dir == 0)
    unc = unc_b.astype(float)
    val = np.where(unc_b, np.log(np.where(unc_b, np.maximum(r0, 1e-300), 1.0)) if log_readings else r0, 0.0)
    w_p = unc + unc.T
    s1 = val + val.T
    rbar_p = np.where(w_p > 0, s1 / np.maximum(w_p, 1), 0.0)
    dev = np.where(unc_b, (val - rbar_p) ** 2, 0.0)
    lsum_p = s1 if log_readings else np.zeros(ranges.shape)
    return PairStatistics(w_p, rbar_p, dev + dev.T, lsum_p, cens_dir + cens_dir.T)


def _slots(k, pad, what):
    """Slots per row: the largest row count ``k``, or ``pad`` when given (an error when it is smaller)."""
    if pad is not None:
        if pad < k:
            raise ValueError(f"{what[0]}={pad} smaller than the largest {what[1]} count {k}")
        return pad
    return k


def _pack(nbr, stats, cnbr, ccount, fixed, lower, upper, coord_mask, max_range, neg_width) -> RangeData:
    """The float32 / int32 RangeData of both builders; ``stats`` = the (N, K) w, rbar, q, lsum, neg tables."""
    n = nbr.shape[0]
    f = jnp.float32
    w, rbar, q, lsum, neg = (jnp.asarray(t, f) for t in stats)
    return RangeData(
        nbr=jnp.asarray(nbr, jnp.int32),
        w=w,
        rbar=rbar,
        q=q,
        lsum=lsum,
        neg=neg,
        cnbr=jnp.asarray(cnbr, jnp.int32),
        ccount=jnp.asarray(ccount, f),
        lower=jnp.asarray(lower, f),
        upper=jnp.asarray(upper, f),
        coord_mask=jnp.asarray(np.ones((n, 2)) if coord_mask is None else coord_mask, f),
        fixed=jnp.asarray(fixed, bool),
        max_range=jnp.asarray(np.inf if max_range is None else max_range, f),
        neg_width=jnp.asarray(neg_width, f),
    )


def _padded_rows(rows, n, pad, what):
    """(N, K) index lists from per-row index arrays (padding slots point at the row itself), and their mask."""
    k = _slots(max([len(r) for r in rows] + [1]), pad, what)
    idx = np.tile(np.arange(n)[:, None], (1, k))
    valid = np.zeros((n, k), bool)
    for i, r in enumerate(rows):
        idx[i, : len(r)] = r
        valid[i, : len(r)] = True
    return idx, valid


def build_range_data(
    ranges: np.ndarray,
    fixed: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    directional: bool = True,
    max_range: float | None = None,
    negative_information: bool = False,
    neg_width: float = 1.0,
    coord_mask: np.ndarray | None = None,
    k_pad: int | None = None,
    kc_pad: int | None = None,
    lognormal: bool = False,
) -> RangeData:
    """Build the padded neighbour lists from a validated N x N range matrix.

    ``lognormal=True`` stores the statistics of log r (``MeasurementModel.log_readings``).
    """
    ranges = np.asarray(ranges, float)
    n = ranges.shape[0]
    neg = np.zeros((n, n))
    if negative_information:
        if max_range is None:
            raise ValueError("negative_information needs max_range")
        neg = negative_weights(ranges, directional)
    st = pair_statistics(ranges, directional, lognormal)
    neg_p = neg + neg.T
    link = (st.w + st.cens + neg_p) > 0
    np.fill_diagonal(link, False)
    nbr, valid = _padded_rows([np.flatnonzero(link[i]) for i in range(n)], n, k_pad, ("k_pad", "neighbour"))
    ii = np.arange(n)[:, None]
    g = lambda m: np.where(valid, m[ii, nbr], 0.0)
    cnbr, cvalid = _padded_rows(
        [np.flatnonzero(st.cens[i] > 0) for i in range(n)], n, kc_pad, ("kc_pad", "censored-partner")
    )
    ccount = np.where(cvalid, st.cens[ii, cnbr], 0.0)
    stats = (g(st.w), g(st.rbar), g(st.q), g(st.lsum), g(neg_p))
    return _pack(nbr, stats, cnbr, ccount, fixed, lower, upper, coord_mask, max_range, neg_width)


def _coo_rows(n, row, col, vals, pad, what):
    """Padded (N, K) tables from (row, col, value...) triples: slots in ascending col order per row, as
    ``_padded_rows`` on a dense pattern; padding slots point at the row itself with value 0."""
    order = np.lexsort((col, row))
    row, col = row[order], col[order]
    counts = np.bincount(row, minlength=n)
    k = _slots(max(int(counts.max()) if counts.size else 0, 1), pad, what)
    slot = np.arange(row.size) - np.repeat(np.cumsum(counts) - counts, counts)
    idx = np.tile(np.arange(n)[:, None], (1, k))
    idx[row, slot] = col
    tables = []
    for v in vals:
        t = np.zeros((n, k))
        t[row, slot] = v[order]
        tables.append(t)
    return idx, tables


def build_range_data_coo(
    n: int,
    pairs: np.ndarray,
    readings: np.ndarray,
    fixed: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    max_range: float | None = None,
    negative_information: bool = False,
    neg_width: float = 1.0,
    coord_mask: np.ndarray | None = None,
    k_pad: int | None = None,
    kc_pad: int | None = None,
    lognormal: bool = False,
) -> RangeData:
    """:func:`build_range_data` from the counted readings as COO: row k of ``pairs`` (M, 2) is one independent
    reading ``readings[k]`` (``RangeProblem.readings_coo()``; each directed reading at most once).  O(M log M)
    time, O(N K + M) memory.  Negative information needs every unmeasured pair (O(N^2)) and is refused here:
    use the dense :func:`build_range_data` (``RangeProblem.ranges``) for it."""
    if negative_information:
        raise ValueError(
            "negative_information: scores every unmeasured pair (O(N^2)); the sparse (COO) builder "
            "does not support it: set negative_information: false, or use the dense "
            "build_range_data on problem.ranges (small networks)"
        )
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    r = np.asarray(readings, float).reshape(-1)
    i, j = pairs[:, 0], pairs[:, 1]
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    uniq, inv = np.unique(lo * n + hi, return_inverse=True)
    zero = r <= 0
    if lognormal and np.any(zero):
        z = np.flatnonzero(zero)
        k = z[np.lexsort((j[z], i[z]))[0]]
        raise ValueError(f"ranges: reading [{i[k]}, {j[k]}] is 0, impossible under the lognormal model")
    cens = (zero & (not lognormal)).astype(float)
    unc = 1.0 - cens
    val = np.where(unc > 0, np.log(np.where(unc > 0, np.maximum(r, 1e-300), 1.0)) if lognormal else r, 0.0)
    m = uniq.size
    w_p = np.bincount(inv, unc, m)
    s1 = np.bincount(inv, val, m)
    rbar_p = np.where(w_p > 0, s1 / np.maximum(w_p, 1), 0.0)
    q_p = np.bincount(inv, np.where(unc > 0, (val - rbar_p[inv]) ** 2, 0.0), m)
    lsum_p = s1 if lognormal else np.zeros(m)
    c_p = np.bincount(inv, cens, m)
    plo, phi = uniq // n, uniq % n
    both = lambda a: np.concatenate([a, a])
    nbr, stats = _coo_rows(
        n,
        np.concatenate([plo, phi]),
        np.concatenate([phi, plo]),
        [both(w_p), both(rbar_p), both(q_p), both(lsum_p)],
        k_pad,
        ("k_pad", "neighbour"),
    )
    c = c_p > 0
    cnbr, (ccount,) = _coo_rows(
        n,
        np.concatenate([plo[c], phi[c]]),
        np.concatenate([phi[c], plo[c]]),
        [both(c_p[c])],
        kc_pad,
        ("kc_pad", "censored-partner"),
    )
    stats = (*stats, np.zeros(nbr.shape))  # w, rbar, q, lsum; no negative information
    return _pack(nbr, stats, cnbr, ccount, fixed, lower, upper, coord_mask, max_range, neg_width)


def data_terms(data: RangeData) -> tuple[bool, bool]:
    """Which optional terms a data set needs: (any censored reading, any negative information)."""
    return bool(np.any(np.asarray(data.ccount) > 0)), bool(np.any(np.asarray(data.neg) > 0))
