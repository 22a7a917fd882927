"""Convergence diagnostics for multi-chain MCMC output (pure NumPy / SciPy).

Every public function takes ``samples`` shaped ``(chain, draw, *event_shape)``
and returns an array of shape ``event_shape`` (a 0-d ``numpy.float64`` for
scalar draws).  Inputs are validated at the boundary: a ``ValueError`` is
raised when ``samples`` has fewer than 2 dimensions, fewer than 4 draws, fewer
than 2 chains (R-hat type diagnostics only) or any non-finite value.

Reference implementations these functions reproduce (see
``tests/test_diagnostics.py``):

==================  =========================================================
``psrf``            ``arviz.rhat(method="identity")`` and
                    ``blackjax.diagnostics.potential_scale_reduction``
                    (identical formula; both matched to float precision).
``split_rhat``      ``arviz.rhat(method="rank")`` (also
                    ``blackjax.diagnostics.rhat`` for an even number of draws).
``ess(.., "bulk")`` ``arviz.ess(method="bulk")`` (also
                    ``blackjax.diagnostics.ess_bulk`` for an even number of
                    draws).
``ess(.., "mean")`` ``arviz.ess(method="mean")`` (also
                    ``blackjax.diagnostics.effective_sample_size`` applied to
                    the *split* chains, for an even number of draws).
``mcse_mean``       ``arviz.mcse(method="mean")``.
==================  =========================================================

Conventions copied from ArviZ so the numbers agree exactly:

* Chain splitting keeps the first ``n // 2`` and the last ``n // 2`` draws of
  each chain; with an odd number of draws the *middle* draw is discarded.
  (BlackJAX's ``_split_chains`` discards the *last* draw instead, so for odd
  ``n`` the split-based BlackJAX diagnostics differ slightly from ArviZ and
  from this module.)
* Rank normalisation pools all split draws of a component, uses average ranks
  for ties and the Blom offset: ``z = Phi^-1((r - 3/8) / (S + 1/4))``.
* ESS uses FFT autocovariances and Geyer's initial positive + initial
  monotone sequence exactly as ArviZ's ``_ess`` (including its loop bounds and
  the ``tau >= 1 / log10(M N)`` floor).  A component whose draws span less
  than ``np.finfo(float).resolution`` gets ESS = number of (split) draws, as
  in ArviZ.
* A constant component has zero within-chain variance, so the R-hat type
  diagnostics return ``nan`` for it (0/0); ``max_psrf`` then returns ``nan``
  too, which makes a "``max_psrf < threshold``" stopping rule conservatively
  keep sampling.
"""

from __future__ import annotations

import numpy as np
from scipy import fft as _sp_fft
from scipy import special as _sp_special
from scipy import stats as _sp_stats

__all__ = [
    "psrf",
    "split_rhat",
    "ess",
    "mcse_mean",
    "summarize",
    "max_psrf",
]

MIN_DRAWS = 4  # per chain, for every diagnostic here
_ESS_METHODS = ("bulk", "mean")


# ---------------------------------------------------------------------------
# Input validation
# ---------------------------------------------------------------------------


def _validate(samples, *, min_chains: int, name: str = "samples") -> np.ndarray:
    """Convert ``samples`` to a float64 array and check shape / finiteness."""
    try:
        x = np.asarray(samples, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(
            f"`{name}` must be convertible to a float array of shape "
            f"(chain, draw, *event_shape); got {type(samples).__name__}"
        ) from err
    if x.ndim < 2:
        raise ValueError(
            f"`{name}` must have shape (chain, draw, *event_shape) with ndim >= 2; "
            f"got an array with shape {x.shape} (ndim={x.ndim})"
        )
    n_chain, n_draw = x.shape[0], x.shape[1]
    if n_chain < min_chains:
        raise ValueError(
            f"`{name}` must contain at least {min_chains} chain(s) (axis 0) for "
            f"this diagnostic; got {n_chain} (shape {x.shape})"
        )
    if n_draw < MIN_DRAWS:
        raise ValueError(
            f"`{name}` must contain at least {MIN_DRAWS} draws per chain (axis 1); got {n_draw} (shape {x.shape})"
        )
    if not np.all(np.isfinite(x)):
        n_bad = int(np.size(x) - np.count_nonzero(np.isfinite(x)))
        raise ValueError(f"`{name}` contains {n_bad} non-finite value(s) (NaN or +/-inf); all draws must be finite")
    return x


def _out(value) -> np.ndarray:
    """Return an ndarray of shape event_shape, or a 0-d np.float64 scalar."""
    return np.asarray(value, dtype=np.float64)[()]


# ---------------------------------------------------------------------------
# Building blocks (operate on validated float64 arrays, chain/draw leading)
# ---------------------------------------------------------------------------


def _split_chains(x: np.ndarray) -> np.ndarray:
    """Split every chain into two halves: (C, N, ...) -> (2C, N // 2, ...).

    Keeps the first and the last ``N // 2`` draws (ArviZ convention), so with
    an odd ``N`` the middle draw is dropped.
    """
    half = x.shape[1] // 2
    return np.concatenate([x[:, :half], x[:, x.shape[1] - half :]], axis=0)


def _z_scale(x: np.ndarray) -> np.ndarray:
    """Rank-normalise each component over all pooled chains and draws."""
    n_chain, n_draw = x.shape[0], x.shape[1]
    size = n_chain * n_draw
    flat = x.reshape(size, -1)
    ranks = _sp_stats.rankdata(flat, method="average", axis=0)
    z = _sp_special.ndtri((ranks - 3.0 / 8.0) / (size + 1.0 / 4.0))
    return z.reshape(x.shape)


def _fold(x: np.ndarray) -> np.ndarray:
    """|x - median| with the median taken over all pooled chains and draws."""
    return np.abs(x - np.median(x, axis=(0, 1)))


def _psrf_raw(x: np.ndarray) -> np.ndarray:
    """Gelman-Rubin PSRF of a (C, N, ...) array, no splitting."""
    n_draw = x.shape[1]
    chain_mean = x.mean(axis=1)
    w = x.var(axis=1, ddof=1).mean(axis=0)
    b = n_draw * chain_mean.var(axis=0, ddof=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        # sqrt(V / W) with V = (n - 1)/n W + B/n, written as in ArviZ/BlackJAX.
        return np.sqrt((b / w + n_draw - 1.0) / n_draw)


def _autocov(x: np.ndarray) -> np.ndarray:
    """Biased autocovariance along axis 1 for every lag, computed by FFT."""
    n_draw = x.shape[1]
    m = _sp_fft.next_fast_len(2 * n_draw)
    centred = x - x.mean(axis=1, keepdims=True)
    f = np.fft.rfft(centred, n=m, axis=1)
    acov = np.fft.irfft(f * np.conjugate(f), n=m, axis=1)[:, :n_draw]
    return acov / n_draw


def _ess_raw(x: np.ndarray) -> np.ndarray:
    """Multi-chain ESS of a (C, N, ...) array (no splitting / normalising).

    Vectorised re-implementation of ArviZ's ``_ess`` (Geyer's initial
    positive sequence followed by the initial monotone sequence), reproducing
    its loop bounds exactly.
    """
    n_chain, n_draw = x.shape[0], x.shape[1]
    event_shape = x.shape[2:]
    flat = x.reshape(n_chain, n_draw, -1)  # (C, N, E)
    n_comp = flat.shape[2]
    total = n_chain * n_draw

    acov = _autocov(flat)  # (C, N, E)
    mean_acov = acov.mean(axis=0)  # (N, E)
    chain_mean = flat.mean(axis=1)  # (C, E)
    mean_var = mean_acov[0] * n_draw / (n_draw - 1.0)
    var_plus = mean_var * (n_draw - 1.0) / n_draw
    if n_chain > 1:
        var_plus = var_plus + chain_mean.var(axis=0, ddof=1)

    # ArviZ returns the number of draws for (numerically) constant components.
    constant = (flat.max(axis=(0, 1)) - flat.min(axis=(0, 1))) < np.finfo(float).resolution
    safe_var_plus = np.where(constant, 1.0, var_plus)

    # Autocorrelation estimates rho_t, t = 0 .. N-1 (rho_0 = 1).
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = 1.0 - (mean_var[None, :] - mean_acov) / safe_var_plus[None, :]
    rho[0] = 1.0

    # ArviZ's positive-sequence loop runs for t = 1, 3, 5, ... while t < N - 3,
    # i.e. it can evaluate at most ``kcap`` pairs beyond the first.
    kcap = max(0, (n_draw - 3) // 2)
    n_pairs = kcap + 1  # pairs P_0 .. P_kcap, lags 0 .. 2 kcap + 1 <= N - 1
    even = rho[0 : 2 * n_pairs : 2]  # (n_pairs, E)
    odd = rho[1 : 2 * n_pairs : 2]
    pair_sum = even + odd

    # Number of pairs m actually evaluated: iteration k (1 <= k <= kcap) runs
    # while all previous pair sums P_0 .. P_{k-1} are > 0.
    if kcap > 0:
        m = np.cumprod(pair_sum[:kcap] > 0.0, axis=0).sum(axis=0)
    else:
        m = np.zeros(n_comp, dtype=int)

    # Initial monotone sequence over pairs 0 .. m-1: running minimum.
    running_min = np.minimum.accumulate(pair_sum, axis=0)
    keep = np.arange(n_pairs)[:, None] < m[None, :]
    sum_pairs = np.sum(np.where(keep, running_min, 0.0), axis=0)

    # Contribution of the last evaluated even lag (ArviZ's "improve estimation").
    cols = np.arange(n_comp)
    rho_even_m = even[m, cols]
    rho_odd_m = odd[m, cols]
    last = np.where((rho_even_m > 0.0) | (rho_even_m + rho_odd_m >= 0.0), rho_even_m, 0.0)

    tau = -1.0 + 2.0 * sum_pairs + last
    tau = np.maximum(tau, 1.0 / np.log10(total))
    out = np.where(constant, float(total), total / tau)
    return out.reshape(event_shape)


def _ess_mean(x: np.ndarray) -> np.ndarray:
    return _ess_raw(_split_chains(x))


def _ess_bulk(x: np.ndarray) -> np.ndarray:
    return _ess_raw(_z_scale(_split_chains(x)))


def _split_rhat(x: np.ndarray) -> np.ndarray:
    split = _split_chains(x)
    bulk = _psrf_raw(_z_scale(split))
    tail = _psrf_raw(_z_scale(_fold(split)))
    # np.fmax would hide a nan from one half; keep nan like ArviZ's max().
    return np.maximum(bulk, tail)


def _mcse_mean(x: np.ndarray) -> np.ndarray:
    n_chain, n_draw = x.shape[0], x.shape[1]
    sd = x.reshape(n_chain * n_draw, *x.shape[2:]).std(axis=0, ddof=1)
    return sd / np.sqrt(_ess_mean(x))


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------


def psrf(samples) -> np.ndarray:
    r"""Classic Gelman-Rubin (1992) potential scale reduction factor.

    No chain splitting and no rank normalisation.  With ``m`` chains of ``n``
    draws, chain means :math:`\bar x_j` and chain variances :math:`s_j^2`
    (``ddof=1``):

    .. math::

        W = \frac{1}{m}\sum_j s_j^2, \qquad
        B = n \cdot \mathrm{Var}_{ddof=1}(\bar x_1, \dots, \bar x_m),

        \hat V = \frac{n-1}{n} W + \frac{B}{n}, \qquad
        \mathrm{PSRF} = \sqrt{\hat V / W}.

    This is exactly what ``arviz.rhat(..., method="identity")`` and
    ``blackjax.diagnostics.potential_scale_reduction`` compute (both write it
    as ``sqrt((B / W + n - 1) / n)``).

    Parameters
    ----------
    samples
        Array of shape ``(chain, draw, *event_shape)`` with at least 2 chains
        and 4 draws, all finite.

    Returns
    -------
    Array of shape ``event_shape`` (0-d float for scalar draws).  Constant
    components give ``nan``.
    """
    x = _validate(samples, min_chains=2)
    return _out(_psrf_raw(x))


def split_rhat(samples) -> np.ndarray:
    """Rank-normalised split R-hat of Vehtari et al. (2021).

    Each chain is split in two halves; the draws are rank-normalised over all
    pooled split draws (Blom offset, average ranks for ties) and the PSRF of
    the result is the *bulk* R-hat.  The same is done for the folded draws
    ``|x - median(x)|`` (the *tail* R-hat).  The result is
    ``max(bulk, tail)``; this matches ``arviz.rhat(..., method="rank")``.
    ``samples``: as for :func:`psrf` (``(chain, draw, *event_shape)``, >= 2
    chains, >= 4 draws, finite); returns an array of shape ``event_shape``.
    """
    x = _validate(samples, min_chains=2)
    return _out(_split_rhat(x))


def ess(samples, method: str = "bulk") -> np.ndarray:
    """Effective sample size of ``samples`` (``(chain, draw, *event_shape)``, >= 1 chain, >= 4 draws, finite).

    ``method="bulk"`` (default): rank-normalised split-chain ESS of Vehtari et
    al. (2021), as ``arviz.ess(method="bulk")``; ``"mean"``: plain split-chain
    ESS (Geyer's initial monotone sequence on FFT autocorrelations), as
    ``arviz.ess(method="mean")``.  Returns an array of shape ``event_shape``
    (0-d float for scalar draws).
    """
    if method not in _ESS_METHODS:
        raise ValueError(f"`method` must be one of {_ESS_METHODS!r}; got {method!r}")
    x = _validate(samples, min_chains=1)
    if method == "bulk":
        return _out(_ess_bulk(x))
    return _out(_ess_mean(x))


def mcse_mean(samples) -> np.ndarray:
    """Monte Carlo standard error of the posterior mean.

    ``sd / sqrt(ess(samples, method="mean"))`` where ``sd`` is the standard
    deviation (``ddof=1``) of all draws pooled over chains; matches
    ``arviz.mcse(method="mean")``.

    Parameters
    ----------
    samples
        Array of shape ``(chain, draw, *event_shape)`` with at least 1 chain
        and 4 draws, all finite.
    """
    x = _validate(samples, min_chains=1)
    return _out(_mcse_mean(x))


def summarize(samples) -> dict[str, np.ndarray]:
    """Per-component summary of ``samples`` shaped ``(chain, draw, *event)``.

    Returns a dict with keys ``"mean"``, ``"sd"`` (pooled, ``ddof=1``),
    ``"psrf"``, ``"split_rhat"``, ``"ess_bulk"`` and ``"mcse_mean"``, each an
    array of shape ``event_shape`` (0-d float for scalar draws).  Requires at
    least 2 chains (for the R-hat entries) and 4 draws.
    """
    x = _validate(samples, min_chains=2)
    n_chain, n_draw = x.shape[0], x.shape[1]
    pooled = x.reshape(n_chain * n_draw, *x.shape[2:])
    return {
        "mean": _out(pooled.mean(axis=0)),
        "sd": _out(pooled.std(axis=0, ddof=1)),
        "psrf": _out(_psrf_raw(x)),
        "split_rhat": _out(_split_rhat(x)),
        "ess_bulk": _out(_ess_bulk(x)),
        "mcse_mean": _out(_mcse_mean(x)),
    }


def max_psrf(samples) -> float:
    """Largest classic PSRF over all event components.

    This is the quantity a Gelman-Rubin stopping rule compares against a
    threshold (e.g. stop once ``max_psrf(samples) < 1.01``).  Returns ``nan``
    if any component is constant (its PSRF is undefined), so such a rule keeps
    sampling.
    """
    x = _validate(samples, min_chains=2)
    values = np.asarray(_psrf_raw(x))
    if values.size == 0:
        raise ValueError(f"`samples` has an empty event shape {x.shape[2:]}; no PSRF to maximise")
    return float(np.max(values))
