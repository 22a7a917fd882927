"""Tests for sensorcal_jax.mcmc.diagnostics.

Reference implementations (read from the installed sources, arviz 0.23.4 and
blackjax 1.7.1):

* ``psrf``: ``arviz.rhat(method="identity")`` (``_rhat``) and
  ``blackjax.diagnostics.potential_scale_reduction`` both compute
  ``sqrt((B / W + n - 1) / n)`` == ``sqrt(V / W)`` with the same W and B, so
  both are compared at float64 precision (rtol 1e-10); BlackJAX in its default
  float32 mode is compared at rtol 1e-5.
* ``split_rhat``: ``arviz.rhat(method="rank")``, exact (rtol 1e-10).
  ``blackjax.diagnostics.rhat`` is the same algorithm, but for an odd number
  of draws BlackJAX's chain split drops the *last* draw while ArviZ drops the
  *middle* one; the tests show blackjax(x) == split_rhat(x[:, :-1]) exactly in
  that case.
* ``ess``: ``arviz.ess(method="bulk" | "mean")``, exact (rtol 1e-10).
  BlackJAX's Geyer truncation differs slightly from ArviZ's (it also applies
  the monotone clamp to the leftover even lag after the positive sequence
  stops, and it does not cap the sequence at lag N - 3), so
  ``blackjax.diagnostics.ess_bulk`` and
  ``blackjax.diagnostics.effective_sample_size`` (on split chains) agree
  exactly for most components and to within 5 % for all of them.
  ``blackjax.diagnostics.effective_sample_size`` on *unsplit* chains is a
  different estimator and is not compared.
* ``mcse_mean``: ``arviz.mcse(method="mean")``, exact.
"""

from __future__ import annotations

import importlib.util
import pathlib
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

try:
    from sensorcal_jax.mcmc import diagnostics as diag
except ImportError:  # package __init__ under construction: load the file directly
    _path = pathlib.Path(__file__).resolve().parents[1] / "sensorcal_jax" / "mcmc" / "diagnostics.py"
    _spec = importlib.util.spec_from_file_location("sensorcal_jax_mcmc_diagnostics", _path)
    diag = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(diag)

with warnings.catch_warnings():
    warnings.simplefilter("ignore", FutureWarning)  # arviz refactor notice
    import arviz as az

RTOL_EXACT = 1e-10


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


def ar1(rng, n_chain, n_draw, phi, event_shape=(), shift=None):
    """Stationary AR(1) chains with unit innovations: x_t = phi x_{t-1} + e_t."""
    e = rng.normal(size=(n_chain, n_draw, *event_shape))
    x = np.empty_like(e)
    x[:, 0] = e[:, 0] / np.sqrt(1.0 - phi**2)
    for t in range(1, n_draw):
        x[:, t] = phi * x[:, t - 1] + e[:, t]
    if shift is not None:
        x = x + np.asarray(shift, dtype=float).reshape((n_chain,) + (1,) * (x.ndim - 1))
    return x


def arviz_call(fn, x, **kwargs):
    """Call an arviz diagnostic on a (chain, draw, *shape) array, return numpy."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = fn(az.convert_to_dataset(np.asarray(x)), **kwargs)
    return np.asarray(out["x"].values)


def mixed_ar1(seed, n_chain=4, n_draw=500, event_shape=(3, 2)):
    """AR(1) chains whose components have different autocorrelations."""
    rng = np.random.default_rng(seed)
    n_comp = int(np.prod(event_shape))
    phis = np.linspace(-0.3, 0.95, n_comp)
    cols = [ar1(rng, n_chain, n_draw, phi) for phi in phis]
    return np.stack(cols, axis=-1).reshape(n_chain, n_draw, *event_shape)


SHAPE_CASES = [
    pytest.param(4, 500, (), 0.0, id="scalar-iid"),
    pytest.param(4, 500, (3, 2), 0.5, id="4x500x3x2-phi0.5"),
    pytest.param(3, 301, (2,), 0.9, id="odd-draws-phi0.9"),
    pytest.param(2, 64, (1,), -0.5, id="anticorrelated-size1-event"),
    pytest.param(6, 7, (2, 2, 2), 0.3, id="few-draws"),
]


@pytest.fixture(scope="module")
def blackjax_diag():
    jax = pytest.importorskip("jax")
    bd = pytest.importorskip("blackjax.diagnostics")
    return jax, bd


# ---------------------------------------------------------------------------
# psrf
# ---------------------------------------------------------------------------


def test_psrf_formula_by_hand():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(3, 10)) + np.array([[0.0], [0.5], [1.0]])
    m, n = x.shape
    chain_means = x.mean(axis=1)
    w = np.mean([np.var(x[j], ddof=1) for j in range(m)])
    b = n * np.sum((chain_means - chain_means.mean()) ** 2) / (m - 1)
    v = (n - 1) / n * w + b / n
    assert diag.psrf(x) == pytest.approx(np.sqrt(v / w), rel=1e-12)


@pytest.mark.parametrize("n_chain,n_draw,event_shape,phi", SHAPE_CASES)
def test_psrf_matches_arviz_identity(n_chain, n_draw, event_shape, phi):
    rng = np.random.default_rng(11)
    x = ar1(rng, n_chain, n_draw, phi, event_shape, shift=rng.normal(size=n_chain) * 0.2)
    ours = diag.psrf(x)
    ref = arviz_call(az.rhat, x, method="identity")
    assert np.shape(ours) == event_shape
    np.testing.assert_allclose(ours, ref, rtol=RTOL_EXACT)


def test_psrf_matches_arviz_on_plain_2d_array():
    x = ar1(np.random.default_rng(5), 4, 200, 0.4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = az.rhat(x, method="identity")
    np.testing.assert_allclose(diag.psrf(x), ref, rtol=RTOL_EXACT)


def test_psrf_matches_blackjax(blackjax_diag):
    jax, bd = blackjax_diag
    x = mixed_ar1(21, n_chain=4, n_draw=500, event_shape=(3, 2))
    x = x + np.array([0.0, 0.0, 0.1, 0.3]).reshape(4, 1, 1, 1)
    ours = diag.psrf(x)
    with jax.enable_x64(True):
        ref64 = np.asarray(bd.potential_scale_reduction(jax.numpy.asarray(x)))
    assert ref64.dtype == np.float64
    np.testing.assert_allclose(ours, ref64, rtol=RTOL_EXACT)
    # default float32 mode: same formula, single precision
    ref32 = np.asarray(bd.potential_scale_reduction(jax.numpy.asarray(x, dtype="float32")))
    np.testing.assert_allclose(ours, ref32, rtol=1e-5)


# ---------------------------------------------------------------------------
# split_rhat
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("n_chain,n_draw,event_shape,phi", SHAPE_CASES)
def test_split_rhat_matches_arviz_rank(n_chain, n_draw, event_shape, phi):
    rng = np.random.default_rng(12)
    x = ar1(rng, n_chain, n_draw, phi, event_shape, shift=rng.normal(size=n_chain) * 0.2)
    ours = diag.split_rhat(x)
    ref = arviz_call(az.rhat, x, method="rank")
    assert np.shape(ours) == event_shape
    np.testing.assert_allclose(ours, ref, rtol=RTOL_EXACT)


def test_split_rhat_matches_arviz_with_ties():
    # discrete draws exercise the average-rank tie handling
    rng = np.random.default_rng(13)
    x = rng.integers(0, 5, size=(4, 200, 3)).astype(float)
    x[3] += rng.integers(0, 2, size=(200, 3))
    np.testing.assert_allclose(diag.split_rhat(x), arviz_call(az.rhat, x, method="rank"), rtol=RTOL_EXACT)


def test_split_rhat_matches_blackjax(blackjax_diag):
    jax, bd = blackjax_diag
    x = mixed_ar1(22, n_chain=4, n_draw=201, event_shape=(3, 2))
    x = x + np.array([0.0, 0.0, 0.1, 0.3]).reshape(4, 1, 1, 1)
    rhat_jit = jax.jit(bd.rhat)
    with jax.enable_x64(True):
        # even number of draws: identical algorithm
        even = x[:, :200]
        np.testing.assert_allclose(
            diag.split_rhat(even), np.asarray(rhat_jit(jax.numpy.asarray(even))), rtol=RTOL_EXACT
        )
        # odd number of draws: blackjax drops the last draw, arviz/ours the middle one
        ref_odd = np.asarray(rhat_jit(jax.numpy.asarray(x)))
    np.testing.assert_allclose(diag.split_rhat(x[:, :-1]), ref_odd, rtol=RTOL_EXACT)
    np.testing.assert_allclose(diag.split_rhat(x), arviz_call(az.rhat, x, method="rank"), rtol=RTOL_EXACT)


# ---------------------------------------------------------------------------
# ess / mcse
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["bulk", "mean"])
@pytest.mark.parametrize("n_chain,n_draw,event_shape,phi", SHAPE_CASES)
def test_ess_matches_arviz(method, n_chain, n_draw, event_shape, phi):
    rng = np.random.default_rng(14)
    x = ar1(rng, n_chain, n_draw, phi, event_shape)
    ours = diag.ess(x, method=method)
    ref = arviz_call(az.ess, x, method=method)
    assert np.shape(ours) == event_shape
    np.testing.assert_allclose(ours, ref, rtol=RTOL_EXACT)


@pytest.mark.parametrize("method", ["bulk", "mean"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_ess_matches_arviz_mixed_autocorrelations(method, seed):
    x = mixed_ar1(seed, n_chain=4, n_draw=300, event_shape=(4, 3))
    x[..., 0, 0] *= 1e-3  # scale must not matter
    np.testing.assert_allclose(diag.ess(x, method=method), arviz_call(az.ess, x, method=method), rtol=RTOL_EXACT)


@pytest.mark.parametrize("method", ["bulk", "mean"])
def test_ess_single_chain_matches_arviz(method):
    x = ar1(np.random.default_rng(15), 1, 400, 0.7, (2,))
    np.testing.assert_allclose(diag.ess(x, method=method), arviz_call(az.ess, x, method=method), rtol=RTOL_EXACT)


def test_ess_matches_blackjax(blackjax_diag):
    """BlackJAX agrees exactly on most components and within 5 % on all.

    The residual differences come from BlackJAX's Geyer truncation: it also
    clamps the leftover even lag with the monotone rule and does not cap the
    positive sequence at lag N - 3 as ArviZ (and Stan) do.
    """
    jax, bd = blackjax_diag
    x = mixed_ar1(23, n_chain=4, n_draw=400, event_shape=(12,))
    with jax.enable_x64(True):
        xj = jax.numpy.asarray(x)
        ref_bulk = np.asarray(jax.jit(bd.ess_bulk)(xj))
        split = jax.numpy.concatenate([xj[:, :200], xj[:, 200:]], axis=0)
        ref_mean = np.asarray(jax.jit(bd.effective_sample_size)(split))
    for ours, ref in [(diag.ess(x, "bulk"), ref_bulk), (diag.ess(x, "mean"), ref_mean)]:
        rel = np.abs(ours / ref - 1.0)
        assert np.all(rel < 0.05), rel
        assert np.mean(rel < 1e-9) >= 0.5, rel


def test_ess_reflects_autocorrelation():
    rng = np.random.default_rng(16)
    n_chain, n_draw = 4, 2000
    total = n_chain * n_draw
    for phi in [0.0, 0.5, 0.9]:
        x = ar1(rng, n_chain, n_draw, phi)
        theory = total * (1.0 - phi) / (1.0 + phi)  # ESS of the mean of an AR(1)
        for method in ["mean", "bulk"]:
            assert 0.7 * theory < diag.ess(x, method) < 1.4 * theory, (phi, method)
    # anticorrelated chains are super-efficient
    assert diag.ess(ar1(rng, n_chain, n_draw, -0.5), "mean") > total


@pytest.mark.parametrize("n_chain,n_draw,event_shape,phi", SHAPE_CASES)
def test_mcse_mean_matches_arviz(n_chain, n_draw, event_shape, phi):
    x = ar1(np.random.default_rng(17), n_chain, n_draw, phi, event_shape)
    ours = diag.mcse_mean(x)
    np.testing.assert_allclose(ours, arviz_call(az.mcse, x, method="mean"), rtol=RTOL_EXACT)
    pooled = x.reshape(n_chain * n_draw, *event_shape)
    np.testing.assert_allclose(ours, pooled.std(axis=0, ddof=1) / np.sqrt(diag.ess(x, method="mean")), rtol=1e-12)


def test_constant_component():
    x = mixed_ar1(18, n_chain=4, n_draw=51, event_shape=(2,))
    x[..., 1] = 3.0
    ess_ref = arviz_call(az.ess, x, method="bulk")
    np.testing.assert_allclose(diag.ess(x), ess_ref, rtol=RTOL_EXACT)
    assert diag.ess(x)[1] == 4 * 2 * 25  # all split draws, as arviz
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning leaks out
        p, r = diag.psrf(x), diag.split_rhat(x)
    assert np.isfinite(p[0]) and np.isnan(p[1])
    assert np.isfinite(r[0]) and np.isnan(r[1])
    assert np.isnan(diag.max_psrf(x))


# ---------------------------------------------------------------------------
# convergence behaviour
# ---------------------------------------------------------------------------


def test_shifted_chains_flagged():
    rng = np.random.default_rng(19)
    x = ar1(rng, 4, 500, 0.5, (3, 2), shift=[0.0, 0.0, 0.0, 2.0])
    assert np.all(diag.psrf(x) > 1.1)
    assert np.all(diag.split_rhat(x) > 1.1)
    assert diag.max_psrf(x) > 1.1


def test_well_mixed_chains_pass():
    rng = np.random.default_rng(20)
    x = rng.normal(size=(4, 2000, 3, 2))
    assert np.all(diag.psrf(x) < 1.01)
    assert np.all(diag.split_rhat(x) < 1.01)
    assert diag.max_psrf(x) < 1.01


def test_folding_detects_scale_only_differences():
    # same mean, one chain 3x wider: classic PSRF is blind, folded split R-hat is not
    rng = np.random.default_rng(7)
    x = rng.normal(size=(4, 1000)) * np.array([1.0, 1.0, 1.0, 3.0])[:, None]
    assert diag.psrf(x) < 1.01
    assert diag.split_rhat(x) > 1.05


def test_splitting_detects_within_chain_drift():
    rng = np.random.default_rng(8)
    n = 1000
    trend = np.linspace(-1.5, 1.5, n)
    x = rng.normal(size=(4, n)) + trend[None, :]  # every chain drifts identically
    assert diag.psrf(x) < 1.01
    assert diag.split_rhat(x) > 1.1


def test_max_psrf_is_max_over_components():
    rng = np.random.default_rng(9)
    x = ar1(rng, 4, 300, 0.3, (3, 2))
    x[:, :, 2, 1] += np.array([0.0, 0.5, 0.0, -0.5])[:, None]
    p = diag.psrf(x)
    assert isinstance(diag.max_psrf(x), float)
    assert diag.max_psrf(x) == np.max(p)
    assert np.argmax(p) == np.ravel_multi_index((2, 1), (3, 2))


# ---------------------------------------------------------------------------
# summarize / output types / invariances
# ---------------------------------------------------------------------------


def test_summarize():
    x = mixed_ar1(24, n_chain=4, n_draw=500, event_shape=(3, 2))
    s = diag.summarize(x)
    assert set(s) == {"mean", "sd", "psrf", "split_rhat", "ess_bulk", "mcse_mean"}
    for v in s.values():
        assert np.shape(v) == (3, 2)
    pooled = x.reshape(-1, 3, 2)
    np.testing.assert_allclose(s["mean"], pooled.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(s["sd"], pooled.std(axis=0, ddof=1), rtol=1e-12)
    np.testing.assert_array_equal(s["psrf"], diag.psrf(x))
    np.testing.assert_array_equal(s["split_rhat"], diag.split_rhat(x))
    np.testing.assert_array_equal(s["ess_bulk"], diag.ess(x, "bulk"))
    np.testing.assert_array_equal(s["mcse_mean"], diag.mcse_mean(x))


def test_scalar_draws_return_0d_float():
    x = ar1(np.random.default_rng(25), 4, 100, 0.2)
    outs = [diag.psrf(x), diag.split_rhat(x), diag.ess(x), diag.ess(x, "mean"), diag.mcse_mean(x)]
    outs += list(diag.summarize(x).values())
    for v in outs:
        assert np.ndim(v) == 0
        assert isinstance(v, float)


def test_size_one_event_dims_are_kept():
    x = ar1(np.random.default_rng(26), 4, 100, 0.2, (1, 3, 1))
    for fn in [diag.psrf, diag.split_rhat, diag.ess, diag.mcse_mean]:
        assert np.shape(fn(x)) == (1, 3, 1)


def test_accepts_lists_ints_and_jax_arrays():
    x = np.random.default_rng(27).integers(0, 10, size=(3, 20, 2))
    ref = diag.psrf(x.astype(float))
    np.testing.assert_allclose(diag.psrf(x.tolist()), ref, rtol=1e-12)
    np.testing.assert_allclose(diag.psrf(x), ref, rtol=1e-12)
    jnp = pytest.importorskip("jax.numpy")
    np.testing.assert_allclose(diag.psrf(jnp.asarray(x, dtype="float32")), ref, rtol=1e-5)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.floats(0.01, 100.0) | st.floats(-100.0, -0.01),
    offset=st.floats(-1e3, 1e3),
)
def test_affine_and_chain_permutation_invariance(seed, scale, offset):
    rng = np.random.default_rng(seed)
    x = ar1(rng, 3, 40, 0.5, (2,), shift=rng.normal(size=3))
    y = scale * x + offset
    perm = rng.permutation(3)
    for fn in [diag.psrf, diag.split_rhat, lambda a: diag.ess(a, "mean"), diag.ess]:
        np.testing.assert_allclose(fn(x[perm]), fn(x), rtol=1e-9)
    for fn in [diag.psrf, lambda a: diag.ess(a, "mean"), diag.ess]:
        np.testing.assert_allclose(fn(y), fn(x), rtol=1e-6)
    # With an even number of pooled draws the two middle draws are exactly
    # equidistant from the median, so the folded ranks contain a tie that
    # rounding breaks differently after an affine map (arviz behaves the same):
    # split R-hat is affine invariant only up to that one swapped rank pair.
    np.testing.assert_allclose(diag.split_rhat(y), diag.split_rhat(x), rtol=2e-2)


def test_bulk_ess_is_rank_invariant():
    x = ar1(np.random.default_rng(28), 4, 300, 0.6, (2,))
    np.testing.assert_allclose(diag.ess(np.exp(x)), diag.ess(x), rtol=1e-12)
    assert not np.allclose(diag.ess(np.exp(x), "mean"), diag.ess(x, "mean"), rtol=1e-3)


# ---------------------------------------------------------------------------
# input validation
# ---------------------------------------------------------------------------

ALL_FUNCS = [
    pytest.param(diag.psrf, id="psrf"),
    pytest.param(diag.split_rhat, id="split_rhat"),
    pytest.param(diag.ess, id="ess_bulk"),
    pytest.param(lambda a: diag.ess(a, method="mean"), id="ess_mean"),
    pytest.param(diag.mcse_mean, id="mcse_mean"),
    pytest.param(diag.summarize, id="summarize"),
    pytest.param(diag.max_psrf, id="max_psrf"),
]
RHAT_FUNCS = [diag.psrf, diag.split_rhat, diag.summarize, diag.max_psrf]


@pytest.mark.parametrize("fn", ALL_FUNCS)
@pytest.mark.parametrize("bad", [np.float64(1.0), np.zeros(10)], ids=["0d", "1d"])
def test_rejects_ndim_below_2(fn, bad):
    with pytest.raises(ValueError, match=r"samples.*ndim"):
        fn(bad)


@pytest.mark.parametrize("fn", ALL_FUNCS)
def test_rejects_fewer_than_4_draws(fn):
    with pytest.raises(ValueError, match=r"samples.*4 draws"):
        fn(np.random.default_rng(0).normal(size=(4, 3, 2)))


@pytest.mark.parametrize("fn", RHAT_FUNCS)
def test_rhat_type_rejects_single_chain(fn):
    with pytest.raises(ValueError, match=r"samples.*2 chain"):
        fn(np.random.default_rng(0).normal(size=(1, 100)))


def test_ess_and_mcse_accept_single_chain():
    x = np.random.default_rng(0).normal(size=(1, 100))
    assert np.isfinite(diag.ess(x)) and np.isfinite(diag.mcse_mean(x))


@pytest.mark.parametrize("fn", ALL_FUNCS)
@pytest.mark.parametrize("bad_value", [np.nan, np.inf, -np.inf], ids=["nan", "inf", "-inf"])
def test_rejects_non_finite(fn, bad_value):
    x = np.random.default_rng(0).normal(size=(4, 50, 2))
    x[2, 17, 1] = bad_value
    with pytest.raises(ValueError, match=r"samples.*non-finite"):
        fn(x)


def test_ess_rejects_unknown_method():
    with pytest.raises(ValueError, match=r"method"):
        diag.ess(np.zeros((4, 10)) + np.arange(10), method="tail")
