"""The range-network log density (thesis Ch.6, Eq. 6.2) against its NumPy oracles.

Property tested throughout: the padded-neighbour-list JAX density
(``logdensity``) equals the dense NumPy oracle (``numpy_logdensity``), and the
O(K) local term (``local_delta``) equals the difference of two full oracle
evaluations and the O(N) oracle ``numpy_local_delta``.  The JAX side is float32,
the oracles float64, so comparisons are relative to the magnitude of the log
densities involved (rtol 1e-4; the float32 rounding error is ~1e-6 relative).

Compilation: every JAX entry point below is a module-level ``jax.jit`` with the
(hashable) ``MeasurementModel`` static, the measurement-model parameters come
from a small fixed set, ``k_pad`` fixes the neighbour width to N - 1 and the
censored list is padded to N - 1 as well (``_pad_censored``; padding slots point
at the row's own node with count 0, exactly the layout ``build_range_data``
uses for its own padding), so shapes repeat across hypothesis examples and each
(model, N) pair compiles once; the property test draws (kind, N) from ``KIND_N``.
Under those conditions the file runs in ~30 s of CPU time.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import stats

from sensorcal_jax.localization.range.proposals import ring_proposal
from sensorcal_jax.localization.range.reference import NumpyRangeKernel
from sensorcal_jax.mcmc.single_site import build_sweep, gaussian_site_proposal, init, sweep_randomness
from sensorcal_jax.models.range import (
    ALL_TERMS,
    KINDS,
    MeasurementModel,
    build_range_data,
    data_terms,
    local_delta,
    logdensity,
    numpy_local_delta,
    numpy_logdensity,
)
from sensorcal_jax.sim import simulate_range_network

# One non-default parameter set per kind (non-default so a parameter that is
# silently ignored shows up); a small set keeps the number of jit compilations down.
MODELS = {
    "gaussian_sqrt": MeasurementModel("gaussian_sqrt", c=1.7),
    "gaussian_const": MeasurementModel("gaussian_const", sigma=0.8),
    "gaussian_prop": MeasurementModel("gaussian_prop", k=0.15),
    "lognormal": MeasurementModel("lognormal", sigma_log=0.3),
}
BOX = 10.0  # node positions in [0, BOX]^2, prior boxes a little larger

HYP = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ---------------------------------------------------------------------------
# jitted entry points (compiled once per (model, shapes))
# ---------------------------------------------------------------------------

# XLA's CPU backend optimisation passes dominate the compile time of these small
# functions (2-3x); the tests check semantics, so they compile at -O0.
_COMPILER_OPTIONS = {"xla_backend_optimization_level": 0}


def _jit(*static):
    return lambda f: jax.jit(f, static_argnums=static, compiler_options=_COMPILER_OPTIONS)


@_jit(0)
def _jax_eval(model, data, x, i, new, active):
    """(logdensity(x), logdensity(x with node i at new), local_delta(x, i, new)).

    The two full densities are one logdensity call on the pair stacked as two chains (one
    copy of the density in the compiled program instead of two; per-chain equality is
    tested separately below).
    """
    both = jnp.stack([x, x.at[i].set(new)], axis=-1)
    ld = logdensity(model, data, both, active)
    return ld[..., 0], ld[..., 1], local_delta(model, data, x, i, new, active)


@_jit(0)
def _ld(model, data, x):
    return logdensity(model, data, x)


@_jit(0)
def _delta(model, data, x, i, new, active):
    return local_delta(model, data, x, i, new, active)


@_jit(0)
def _jax_eval_variants(model, data, x, i, new):
    """active=None with all terms, and active=None with terms=(False, False)."""
    no = (False, False)
    return (
        logdensity(model, data, x),
        local_delta(model, data, x, i, new),
        logdensity(model, data, x, None, no),
        local_delta(model, data, x, i, new, None, no),
    )


def _pad_censored(data, width):
    """Pad the censored-reading list to ``width`` slots (self-pointing, count 0), in NumPy."""
    cnbr, ccount = np.asarray(data.cnbr), np.asarray(data.ccount)
    n, kc = cnbr.shape
    if kc == width:
        return data
    assert kc < width
    pad_n = np.tile(np.arange(n, dtype=cnbr.dtype)[:, None], (1, width - kc))
    return data._replace(
        cnbr=jnp.asarray(np.concatenate([cnbr, pad_n], 1)),
        ccount=jnp.asarray(np.concatenate([ccount, np.zeros((n, width - kc), ccount.dtype)], 1)),
    )


# ---------------------------------------------------------------------------
# random networks
# ---------------------------------------------------------------------------


def make_network(seed, n, kind, directional, p_missing, p_zero, one_sided_missing):
    """Readings simulated from true positions; evaluation happens at other positions."""
    rng = np.random.default_rng(seed)
    model = MODELS[kind]
    truth = rng.uniform(0.0, BOX, (n, 2))
    d = np.linalg.norm(truth[:, None] - truth[None], axis=-1)
    r = model.sample(rng, np.maximum(d, 0.05))
    if kind == "lognormal":
        r = np.maximum(r, 1e-3)  # lognormal readings are positive
    miss = rng.random((n, n)) < p_missing
    zero = rng.random((n, n)) < p_zero
    if not directional:
        r = np.triu(r, 1) + np.triu(r, 1).T
        zero = np.triu(zero, 1) | np.triu(zero, 1).T
        if not one_sided_missing:
            miss = np.triu(miss, 1) | np.triu(miss, 1).T
    if kind != "lognormal":
        r = np.where(zero, 0.0, r)
    r = np.where(miss, np.nan, r)
    np.fill_diagonal(r, np.nan)
    margin = rng.uniform(0.2, 1.0, (n, 1))
    lower = np.repeat(-margin, 2, 1)
    upper = BOX + np.repeat(margin, 2, 1)
    return model, r, lower, upper


# (kind, N) pairs the property test draws from: every N in 3..8 and every kind with two
# network sizes, 8 jit compilations in all (drawing kind and N independently would compile
# for almost every example and take ~4x longer).
KIND_N = [
    ("gaussian_sqrt", 3),
    ("gaussian_sqrt", 8),
    ("gaussian_const", 4),
    ("gaussian_const", 7),
    ("gaussian_prop", 5),
    ("gaussian_prop", 8),
    ("lognormal", 6),
    ("lognormal", 3),
]
N_OF = {"gaussian_sqrt": 8, "gaussian_const": 7, "gaussian_prop": 5, "lognormal": 6}  # reuse compilations


@st.composite
def scenarios(draw):
    kind, n = draw(st.sampled_from(KIND_N))
    sc = dict(
        seed=draw(st.integers(0, 2**32 - 1)),
        n=n,
        kind=kind,
        directional=draw(st.booleans()),
        p_missing=draw(st.sampled_from([0.0, 0.3, 0.7])),
        p_zero=draw(st.sampled_from([0.0, 0.2])),
        one_sided_missing=draw(st.booleans()),
        negative=draw(st.booleans()),
        max_range=draw(st.floats(2.0, 9.0)),
        neg_width=draw(st.sampled_from([0.5, 1.0, 2.0])),
        active=draw(st.sampled_from(["all", "random"])),
        node=draw(st.integers(0, n - 1)),
        new_outside=draw(st.booleans()),
        x_outside=draw(st.integers(0, 9)) == 0,  # occasionally the current state is outside the box
    )
    return sc


def _scenario(seed, **changes):
    """A fixed scenario, as ``scenarios`` draws them: 8 nodes, directional Gaussian-sqrt readings, 30% missing,
    no zeros nor negative information, every node active, state and proposal in the box; ``changes`` override."""
    base = dict(
        seed=seed,
        n=8,
        kind="gaussian_sqrt",
        directional=True,
        p_missing=0.3,
        p_zero=0.0,
        one_sided_missing=False,
        negative=False,
        max_range=5.0,
        neg_width=1.0,
        active="all",
        node=0,
        new_outside=False,
        x_outside=False,
    )
    return {**base, **changes}


def _setup(sc):
    model, r, lower, upper = make_network(
        sc["seed"], sc["n"], sc["kind"], sc["directional"], sc["p_missing"], sc["p_zero"], sc["one_sided_missing"]
    )
    n = sc["n"]
    rng = np.random.default_rng(sc["seed"] + 1)
    kw = dict(
        directional=sc["directional"],
        max_range=sc["max_range"] if sc["negative"] else None,
        negative_information=sc["negative"],
        neg_width=sc["neg_width"],
    )
    data = build_range_data(r, np.zeros(n, bool), lower, upper, k_pad=n - 1, lognormal=sc["kind"] == "lognormal", **kw)
    data = _pad_censored(data, n - 1)
    act = np.ones(n) if sc["active"] == "all" else (rng.random(n) < 0.5).astype(float)
    # float32 positions, and the oracle sees exactly the same (rounded) numbers
    x = rng.uniform(0.0, BOX, (n, 2)).astype(np.float32)
    if sc["x_outside"]:
        x[rng.integers(n)] = [BOX + 5.0, -3.0]
    if sc["new_outside"]:
        new = np.array([rng.uniform(-4.0, -1.5), rng.uniform(0, BOX)], np.float32)[rng.permutation(2)]
    else:
        new = rng.uniform(0.0, BOX, 2).astype(np.float32)
    okw = dict(kw, lower=lower, upper=upper, active=act)
    if not sc["negative"]:
        okw["max_range"] = None
    return model, r, data, act, x, new, okw


def _close(got, want, scale, rtol=1e-4):
    """float32 JAX value vs float64 oracle, relative to ``scale`` (>= 1); -inf must match exactly."""
    if not np.isfinite(want):
        return got == want
    return np.isfinite(got) and abs(got - want) <= rtol * (1.0 + scale)


# ---------------------------------------------------------------------------
# 1. JAX density == dense oracle; local term == difference of full densities
# ---------------------------------------------------------------------------


@HYP
@given(sc=scenarios())
def test_logdensity_and_local_delta_match_oracle(sc):
    model, r, data, act, x, new, okw = _setup(sc)
    i = sc["node"]
    x64 = x.astype(float)
    x_new = x64.copy()
    x_new[i] = new
    ref_old = numpy_logdensity(model, x64, r, **okw)
    ref_new = numpy_logdensity(model, x_new, r, **okw)
    ref_local = numpy_local_delta(model, x64, i, new.astype(float), r, **okw)
    j_old, j_new, j_delta = (
        float(v) for v in _jax_eval(model, data, jnp.asarray(x), i, jnp.asarray(new), jnp.asarray(act, jnp.float32))
    )

    scale = abs(ref_old) if np.isfinite(ref_old) else 0.0
    scale_new = abs(ref_new) if np.isfinite(ref_new) else 0.0
    assert _close(j_old, ref_old, scale), (j_old, ref_old)
    assert _close(j_new, ref_new, scale_new), (j_new, ref_new)

    # the local term is the change of the full log density ...
    if sc["new_outside"]:
        assert j_delta == -np.inf and ref_local == -np.inf
    if np.isfinite(ref_old):
        want = ref_new - ref_old  # -inf when new leaves the box
        assert _close(j_delta, want, scale + scale_new), (j_delta, want)
        # ... and the two oracles agree with each other to float64 precision
        if np.isfinite(want):
            assert ref_local == pytest.approx(want, rel=1e-9, abs=1e-9 * (1 + scale + scale_new))
        else:
            assert ref_local == -np.inf
    else:
        # current state outside the box: the full density is -inf at x; local_delta only
        # judges the new position (-inf only when *new* leaves node i's box), and otherwise
        # is the change of the density without the box prior
        assert j_old == -np.inf
        nobox = dict(okw, lower=None, upper=None)
        u_old, u_new = numpy_logdensity(model, x64, r, **nobox), numpy_logdensity(model, x_new, r, **nobox)
        want = u_new - u_old if np.isfinite(ref_local) else -np.inf
        assert _close(j_delta, want, abs(u_old) + abs(u_new)), (j_delta, want)
        assert _close(ref_local, want, abs(u_old) + abs(u_new), rtol=1e-9)


def test_active_none_equals_all_active_and_terms_flags():
    """active=None is "all active"; terms=(False, False) is exact when data_terms says so."""
    n = 8
    sc = _scenario(3, node=2)
    model, r, data, act, x, new, okw = _setup(sc)
    r = np.where(r == 0, 0.5, r)  # the sampler truncates some small-distance draws to 0
    data = _pad_censored(build_range_data(r, np.zeros(n, bool), okw["lower"], okw["upper"], k_pad=n - 1), n - 1)
    assert data_terms(data) == (False, False)
    a_old, _, a_delta = _jax_eval(model, data, jnp.asarray(x), 2, jnp.asarray(new), jnp.ones(n))
    b_old, b_delta, c_old, c_delta = _jax_eval_variants(model, data, jnp.asarray(x), 2, jnp.asarray(new))
    assert float(a_old) == pytest.approx(float(b_old), rel=1e-6)
    assert float(a_delta) == pytest.approx(float(b_delta), rel=1e-5, abs=1e-4)
    assert float(c_old) == pytest.approx(float(b_old), rel=1e-6)
    assert float(c_delta) == pytest.approx(float(b_delta), rel=1e-5, abs=1e-4)
    # with censored readings and negative information present, data_terms reports both
    sc2 = dict(sc, p_zero=0.3, negative=True)
    _, _, data2, *_ = _setup(sc2)
    assert data_terms(data2) == (True, True)


def test_unpadded_censored_list_gives_same_values():
    """The tests pad the censored list; the builder's own (narrower) list gives the same density."""
    sc = _scenario(11, n=7, kind="gaussian_const", p_zero=0.2, negative=True, max_range=4.0, active="random", node=4)
    model, r, data, act, x, new, okw = _setup(sc)
    raw = build_range_data(
        r,
        np.zeros(7, bool),
        okw["lower"],
        okw["upper"],
        directional=True,
        max_range=4.0,
        negative_information=True,
        neg_width=1.0,
    )
    assert raw.cnbr.shape[1] < 6  # the padding really changed the shape
    assert np.any(np.asarray(raw.ccount) > 0)
    # logdensity runs the same row function as local_delta, censored list included
    a = float(_ld(model, data, jnp.asarray(x)))
    b = float(_ld(model, raw, jnp.asarray(x)))
    assert a == pytest.approx(b, rel=1e-6, abs=1e-4)
    x2 = x.copy()
    x2[4] = new
    assert float(_ld(model, data, jnp.asarray(x2))) == pytest.approx(
        float(_ld(model, raw, jnp.asarray(x2))), rel=1e-6, abs=1e-4
    )


def test_lognormal_zero_reading_is_refused():
    """log r of a 0 reading is -inf under the lognormal model: refused with a message, not clamped."""
    r = np.array([[np.nan, 0.0, 2.0], [1.0, np.nan, 3.0], [2.5, 2.0, np.nan]])
    lo, hi = np.full((3, 2), -5.0), np.full((3, 2), 5.0)
    with pytest.raises(ValueError, match="lognormal"):
        build_range_data(r, np.zeros(3, bool), lo, hi, directional=True, lognormal=True)


# ---------------------------------------------------------------------------
# 2. batched chains
# ---------------------------------------------------------------------------


def test_batched_chains_equal_per_chain():
    """Chains in trailing axes (here a 2-D chain shape; the sweep tests below use 1-D chains)."""
    chain_shape = (2, 3)
    n = 8
    sc = _scenario(21, p_zero=0.2, negative=True, active="random", node=1)
    model, r, data, act, _, _, okw = _setup(sc)
    rng = np.random.default_rng(5)
    xs = rng.uniform(0, BOX, (n, 2) + chain_shape).astype(np.float32)
    news = rng.uniform(0, BOX, (2,) + chain_shape).astype(np.float32)
    flat_news = news.reshape(2, -1)
    flat_news[:, 0] = [-2.0, 3.0]  # one chain proposes outside the box -> -inf in that chain only
    news = flat_news.reshape(news.shape)
    a = jnp.asarray(act, jnp.float32)
    b_old, b_new, b_delta = _jax_eval(model, data, jnp.asarray(xs), 1, jnp.asarray(news), a)
    assert b_old.shape == chain_shape and b_delta.shape == chain_shape
    for c in np.ndindex(*chain_shape):
        idx = (slice(None), slice(None)) + c
        s_old, s_new, s_delta = _jax_eval(
            model, data, jnp.asarray(xs[idx]), 1, jnp.asarray(news[(slice(None),) + c]), a
        )
        np.testing.assert_allclose(float(b_old[c]), float(s_old), rtol=1e-6)
        np.testing.assert_allclose(float(b_new[c]), float(s_new), rtol=1e-6)
        np.testing.assert_allclose(float(b_delta[c]), float(s_delta), rtol=1e-5, atol=1e-4)
        ref = numpy_local_delta(model, xs[idx].astype(float), 1, news[(slice(None),) + c].astype(float), r, **okw)
        assert _close(float(b_delta[c]), ref, abs(float(s_old)) + abs(float(s_new)) if np.isfinite(ref) else 0)
    assert float(b_delta.reshape(-1)[0]) == -np.inf
    assert np.all(np.isfinite(np.asarray(b_delta).reshape(-1)[1:]))


# ---------------------------------------------------------------------------
# 3. symmetric data count each pair once
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("negative", [False, True])
def test_symmetric_data_counts_each_pair_once(kind, negative):
    """For a symmetric matrix (values and missing pattern), directional=True counts every
    reading twice (r_ij and r_ji are the same number, taken as two readings) and every
    unmeasured pair's negative information twice (both directions), so

        logdensity(directional=False) == 0.5 * logdensity(directional=True)

    exactly, censored readings, the lognormal normalising constant and the active mask
    included (each directed term of a pair carries the same activity weight), and the
    same holds for local_delta.  Checked for JAX and for the NumPy oracle.
    """
    n = N_OF[kind]
    model, r, lower, upper = make_network(31, n, kind, False, 0.3, 0.2, False)
    assert np.array_equal(np.isnan(r), np.isnan(r.T)) and np.allclose(np.nan_to_num(r), np.nan_to_num(r.T))
    rng = np.random.default_rng(4)
    act = (rng.random(n) < 0.5).astype(float)
    x = rng.uniform(0, BOX, (n, 2)).astype(np.float32)
    new = rng.uniform(0, BOX, 2).astype(np.float32)
    kw = dict(max_range=5.0 if negative else None, negative_information=negative, neg_width=1.0)
    vals = {}
    for directional in (True, False):
        data = build_range_data(
            r,
            np.zeros(n, bool),
            lower,
            upper,
            directional=directional,
            k_pad=n - 1,
            lognormal=kind == "lognormal",
            **kw,
        )
        data = _pad_censored(data, n - 1)
        j_old, _, j_delta = _jax_eval(model, data, jnp.asarray(x), 3, jnp.asarray(new), jnp.asarray(act, jnp.float32))
        okw = dict(kw, directional=directional, lower=lower, upper=upper, active=act)
        vals[directional] = (
            float(j_old),
            float(j_delta),
            numpy_logdensity(model, x.astype(float), r, **okw),
            numpy_local_delta(model, x.astype(float), 3, new.astype(float), r, **okw),
        )
    sym, dirn = vals[False], vals[True]
    # oracle: exact to float64 rounding
    assert sym[2] == pytest.approx(0.5 * dirn[2], rel=1e-12, abs=1e-9)
    assert sym[3] == pytest.approx(0.5 * dirn[3], rel=1e-12, abs=1e-9)
    # JAX (float32)
    assert sym[0] == pytest.approx(0.5 * dirn[0], rel=1e-5, abs=1e-3)
    assert sym[1] == pytest.approx(0.5 * dirn[1], rel=1e-5, abs=1e-3 + 1e-5 * abs(dirn[0]))
    assert sym[0] == pytest.approx(sym[2], rel=1e-5, abs=1e-3)


def test_symmetric_one_sided_reading_counts_once():
    """directional=False with only r_ji present (lower triangle) still counts that one reading."""
    model = MeasurementModel("gaussian_const", sigma=0.5)
    r = np.full((2, 2), np.nan)
    r[1, 0] = 3.0
    x = np.array([[0.0, 0.0], [2.5, 0.0]], np.float32)
    lo, hi = np.full((2, 2), -10.0), np.full((2, 2), 10.0)
    d = math.sqrt(2.5**2 + 1e-6)
    want = stats.norm.logpdf(3.0, loc=d, scale=0.5)
    for directional in (True, False):
        data = build_range_data(r, np.zeros(2, bool), lo, hi, directional=directional)
        assert float(_ld(model, data, jnp.asarray(x))) == pytest.approx(want, rel=1e-5)
        assert numpy_logdensity(model, x.astype(float), r, directional=directional) == pytest.approx(want, rel=1e-12)


# ---------------------------------------------------------------------------
# 4. censoring
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("c", [1.0, 2.5])
@pytest.mark.parametrize("dist", [0.7, 3.0, 12.0])
def test_censored_reading_scores_log_phi(c, dist):
    """r = 0 under gaussian_sqrt: log P(r_raw <= 0 | d) = log Phi(-d / sqrt(c d))."""
    model = MeasurementModel("gaussian_sqrt", c=c)
    x = np.array([[1.0, 2.0], [1.0 + dist * 0.6, 2.0 + dist * 0.8]], np.float32)
    d = math.sqrt(float(np.sum((x[1].astype(float) - x[0]) ** 2)) + 1e-6)  # the model's smoothed distance
    want = stats.norm.logcdf(-d / math.sqrt(c * d))
    lo, hi = np.full((2, 2), -20.0), np.full((2, 2), 20.0)
    # one reading per pair (symmetric) -> once; two directed zero readings -> twice
    r = np.array([[np.nan, 0.0], [0.0, np.nan]])
    data_s = build_range_data(r, np.zeros(2, bool), lo, hi, directional=False)
    data_d = build_range_data(r, np.zeros(2, bool), lo, hi, directional=True)
    assert float(_ld(model, data_s, jnp.asarray(x))) == pytest.approx(want, rel=1e-5)
    assert float(_ld(model, data_d, jnp.asarray(x))) == pytest.approx(2 * want, rel=1e-5)
    assert numpy_logdensity(model, x.astype(float), r, directional=False) == pytest.approx(want, rel=1e-10)
    assert float(model.logpdf(np.float64(0.0), np.float64(d), xp=np)) == pytest.approx(want, rel=1e-12)
    # one zero and one positive directed reading: censored term + Gaussian density
    r2 = np.array([[np.nan, 0.0], [dist, np.nan]])
    data_m = build_range_data(r2, np.zeros(2, bool), lo, hi, directional=True)
    want2 = want + stats.norm.logpdf(dist, loc=d, scale=math.sqrt(c * d))
    assert float(_ld(model, data_m, jnp.asarray(x))) == pytest.approx(want2, rel=1e-5)


def test_censored_readings_other_gaussian_models():
    x = np.array([[0.0, 0.0], [4.0, 0.0]], np.float32)
    d = math.sqrt(16.0 + 1e-6)
    r = np.array([[np.nan, 0.0], [0.0, np.nan]])
    lo, hi = np.full((2, 2), -20.0), np.full((2, 2), 20.0)
    data = build_range_data(r, np.zeros(2, bool), lo, hi, directional=False)
    for model, sd in [
        (MeasurementModel("gaussian_const", sigma=1.5), 1.5),
        (MeasurementModel("gaussian_prop", k=0.6), 0.6 * d),
    ]:
        want = stats.norm.logcdf(-d / sd)
        assert float(_ld(model, data, jnp.asarray(x))) == pytest.approx(want, rel=1e-5)


# ---------------------------------------------------------------------------
# 5. MeasurementModel
# ---------------------------------------------------------------------------


def test_measurement_model_validation():
    with pytest.raises(ValueError, match="kind"):
        MeasurementModel("gaussian")
    for kind, name in (
        ("gaussian_sqrt", "c"),
        ("gaussian_const", "sigma"),
        ("gaussian_prop", "k"),
        ("lognormal", "sigma_log"),
    ):
        for bad in (0.0, -1.0, float("nan"), float("inf"), "1.0", None):
            with pytest.raises(ValueError, match=name):
                MeasurementModel(kind, **{name: bad})
    with pytest.raises(ValueError, match="takes the parameters"):
        MeasurementModel("gaussian_sqrt", sigma=1.0)  # a parameter of another kind
    with pytest.raises(ValueError, match="unknown keys"):
        MeasurementModel.from_config({"kind": "gaussian_const", "sd": 2.0})
    with pytest.raises(ValueError, match="kind"):
        MeasurementModel.from_config("laplace")
    with pytest.raises(ValueError, match="path_loss_exponent"):
        MeasurementModel.from_config({"sigma_db": 6.0})
    with pytest.raises(ValueError, match="sigma"):
        MeasurementModel.from_config({"kind": "gaussian_const", "sigma": -2})
    assert MeasurementModel.from_config(None) == MeasurementModel()
    assert MeasurementModel.from_config("gaussian_prop") == MeasurementModel("gaussian_prop")
    m = MeasurementModel.from_config({"kind": "gaussian_const", "sigma": 2})
    assert m.kind == "gaussian_const" and m.sigma == 2.0 and isinstance(m.sigma, float)
    hash(m)  # static jit argument


def test_from_rssi_formula():
    # log-distance path loss: P = P0 - 10 n log10 d + N(0, sigma_db^2)  =>  the inverted
    # distance has log d_hat = log d - X ln(10) / (10 n), so sigma_log = sigma_db ln10 / (10 n)
    for sdb, n in [(6.0, 3.0), (4.0, 2.0), (8.0, 4.5)]:
        want = sdb * math.log(10) / (10 * n)
        m = MeasurementModel.from_rssi(sdb, n)
        assert m.kind == "lognormal" and m.sigma_log == pytest.approx(want, rel=1e-14)
        m2 = MeasurementModel.from_config({"sigma_db": sdb, "path_loss_exponent": n})
        assert m2 == m
    # and by simulation: invert simulated RSSI, the log error has sd sigma_log
    rng = np.random.default_rng(0)
    sdb, n, d = 6.0, 3.0, 20.0
    p = -40.0 - 10 * n * np.log10(d) + sdb * rng.standard_normal(200_000)
    d_hat = 10 ** ((-40.0 - p) / (10 * n))
    assert np.std(np.log(d_hat)) == pytest.approx(MeasurementModel.from_rssi(sdb, n).sigma_log, rel=0.01)


@pytest.mark.parametrize(
    "model, sd_of",
    [
        (MeasurementModel("gaussian_sqrt", c=1.0), lambda d: np.sqrt(d)),
        (MeasurementModel("gaussian_sqrt", c=2.0), lambda d: np.sqrt(2 * d)),
        (MeasurementModel("gaussian_const", sigma=3.0), lambda d: 3.0),
        (MeasurementModel("gaussian_prop", k=0.1), lambda d: 0.1 * d),
        (MeasurementModel("lognormal", sigma_log=0.2), None),
    ],
)
def test_sample_nonnegative_and_moments(model, sd_of):
    rng = np.random.default_rng(1)
    # never negative, even at d = 0 and tiny d where the Gaussian draws are often < 0
    small = model.sample(rng, np.repeat([0.0, 1e-6, 0.01, 0.5, 1.0], 4000))
    assert small.shape == (20000,) and np.all(small >= 0) and np.all(np.isfinite(small))
    if model.kind != "lognormal":
        assert np.any(small == 0)  # the truncation actually happens
    # large d: truncation negligible (>= 10 sd away) -> mean d, sd sd(d).
    # M = 40000 draws: se(mean) = sd/200, se(sd) ~ sd/283; tolerance 5 se.
    m_draws = 40000
    d = 400.0
    r = model.sample(rng, np.full(m_draws, d))
    assert np.all(r > 0)
    if model.kind == "lognormal":
        lr = np.log(r)  # log r ~ N(log d, sigma_log^2)
        s = model.sigma_log
        assert abs(lr.mean() - math.log(d)) < 5 * s / math.sqrt(m_draws)
        assert abs(lr.std() - s) < 5 * s / math.sqrt(2 * m_draws)
    else:
        sd = sd_of(d)
        assert abs(r.mean() - d) < 5 * sd / math.sqrt(m_draws)
        assert abs(r.std() - sd) < 5 * sd / math.sqrt(2 * m_draws)


# ---------------------------------------------------------------------------
# 6. JAX single-site sweep == NumPy reference sweep, from the same random numbers
# ---------------------------------------------------------------------------

C_SWEEP = 4
N_SWEEPS = 3


def _sweep_problem(seed, kind):
    """A simulated network (beacons fixed), a random active mask, initial states near the truth."""
    model = MODELS[kind] if kind != "gaussian_sqrt" else MeasurementModel("gaussian_sqrt")
    sim = simulate_range_network(seed=seed, n_sensors=6, n_beacons=3, area=20.0, sensing_range=14.0, measurement=model)
    r = sim["ranges"]
    if kind == "lognormal":
        r = np.where(r == 0, np.nan, r)
    n = r.shape[0]
    rng = np.random.default_rng(seed)
    fixed = np.zeros(n, bool)
    fixed[sim["anchors"]] = True
    lower = np.full((n, 2), -2.0)
    upper = np.full((n, 2), 22.0)
    active = (rng.random(n) < 0.7).astype(np.float32)
    active[sim["anchors"]] = 1.0
    x0 = sim["positions"][:, :, None] + rng.normal(0, 1.5, (n, 2, C_SWEEP)) * (~fixed)[:, None, None]
    x0 = np.clip(x0, -1.9, 21.9).astype(np.float32)
    scales = rng.uniform(0.5, 2.0, n).astype(np.float32)
    sites = np.flatnonzero(~fixed).astype(np.int32)
    return model, r, fixed, lower, upper, active, x0, scales, sites


@_jit(0, 1, 2, 3, 4, 5)
def _run_sweep(model, order, p_rotate, p_reflect, p_trilat, gaussian, data, active, key, pos, scales, sites):
    """One JAX sweep, and the random numbers it consumed.

    The data are a traced argument, so one compilation serves every seed.  build_sweep
    draws its randomness internally as sweep_randomness(key, sites, site_dim, chain_shape,
    order, dtype, proposal.n_aux); the same call here returns those draws for the reference.
    """
    prop = gaussian_site_proposal if gaussian else ring_proposal(data, active, p_rotate, p_reflect, p_trilat, model)
    sweep = build_sweep(lambda x, i, new: local_delta(model, data, x, i, new, active, ALL_TERMS), order, proposal=prop)
    state, info = sweep(key, init(pos, lambda x: logdensity(model, data, x, active)), scales, sites)
    rnd = sweep_randomness(key, sites, 2, pos.shape[2:], order, pos.dtype, prop.n_aux, prop.n_shared_aux)
    return state.position, info.accepted, info.proposed, rnd


def _sweep_data(r, fixed, lower, upper, kind):
    n = r.shape[0]
    data = build_range_data(r, fixed, lower, upper, directional=True, lognormal=kind == "lognormal", k_pad=n - 1)
    return _pad_censored(data, n - 1)


def _compare_sweeps(seed, kind, order, p_rotate, p_reflect, gaussian=False, p_trilat=0.0):
    model, r, fixed, lower, upper, active, x0, scales, sites = _sweep_problem(seed, kind)
    data = _sweep_data(r, fixed, lower, upper, kind)
    kernel = NumpyRangeKernel(
        model,
        r,
        lower,
        upper,
        directional=True,
        active=active,
        p_rotate=p_rotate,
        p_reflect=p_reflect,
        p_trilat=p_trilat,
    )
    n_aux = 0 if gaussian else 4
    pos = jnp.asarray(x0)
    xs = [x0[:, :, c].astype(np.float64) for c in range(C_SWEEP)]
    min_margin = np.inf
    n_decisions = n_accepted = 0
    moves_seen = set()
    for t, key in enumerate(jax.random.split(jax.random.PRNGKey(seed), N_SWEEPS)):
        pos, acc, prop, rnd = _run_sweep(
            model,
            order,
            p_rotate,
            p_reflect,
            p_trilat,
            gaussian,
            data,
            jnp.asarray(active),
            key,
            pos,
            jnp.asarray(scales)[:, None],
            jnp.asarray(sites),
        )
        assert rnd.aux.shape == (len(sites), n_aux, C_SWEEP)
        site, noise, aux, log_u = (np.asarray(v, np.float64) for v in rnd)
        site = site.astype(int)
        acc, prop = np.asarray(acc), np.asarray(prop)
        for c in range(C_SWEEP):
            # margins |log u - delta| of every decision in this sweep, replayed step by step in
            # float64 (the reference's own propose/local_delta): float32 JAX can only flip a decision
            # whose margin is below ~1e-4, so a margin > 1e-3 means the decisions must agree exactly.
            X = xs[c].copy()
            for s in range(len(site)):
                a_s = aux[s, :, c] if n_aux else np.zeros(4)
                new, mv, log_h = kernel.propose(X, site[s], noise[s, :, c], a_s, scales[site[s]])
                moves_seen.add(mv)
                delta = kernel.local_delta(X, site[s], new) + log_h
                if np.isfinite(delta):
                    min_margin = min(min_margin, abs(log_u[s, c] - delta))
                if log_u[s, c] < delta:
                    X[site[s]] = new
            xs[c], acc_np, prop_np = kernel.sweep(xs[c], site, noise[:, :, c], aux[:, :, c], log_u[:, c], scales)
            np.testing.assert_array_equal(xs[c], X)  # the replay is the reference sweep
            np.testing.assert_array_equal(acc[:, :, c].sum(0), acc_np, err_msg=f"sweep {t} chain {c}")
            np.testing.assert_array_equal(prop[:, :, c].sum(0), prop_np)
            np.testing.assert_allclose(
                np.asarray(pos[:, :, c]), xs[c], atol=2e-4, rtol=0, err_msg=f"sweep {t} chain {c}"
            )
            n_decisions += len(site)
            n_accepted += int(acc_np.sum())
    # Seeds are chosen so that no decision is a near tie. Checked off-line (move type shared across
    # chains): over seeds 0-11 of the first two configurations every run agreed exactly on every
    # decision, and 2 of the 24 runs (seeds 0 and 6 of the first) stopped here on a margin below 1e-3.
    assert min_margin > 1e-3, f"seed {seed}: a near-tie decision (margin {min_margin:.2e}); pick another seed"
    return n_decisions, n_accepted, moves_seen, acc


@pytest.mark.parametrize(
    "seed, kind, order, p_rotate, p_reflect, p_trilat",
    [
        (1, "gaussian_sqrt", "systematic", 0.2, 0.2, 0.0),
        (2, "lognormal", "random", 0.3, 0.3, 0.0),
        (3, "gaussian_const", "random", 0.0, 0.0, 0.0),  # no ring moves: plain random walk through ring_proposal
        (7, "gaussian_sqrt", "random", 0.2, 0.2, 0.3),  # with trilateration (Hastings factor)
        (8, "lognormal", "systematic", 0.1, 0.1, 0.4),
        (6, "gaussian_prop", "random", 0.0, 0.0, 0.5),
    ],
)
def test_jax_sweep_matches_numpy_reference(seed, kind, order, p_rotate, p_reflect, p_trilat):
    n_dec, n_acc, moves, acc = _compare_sweeps(seed, kind, order, p_rotate, p_reflect, p_trilat=p_trilat)
    # the comparison is not vacuous: both accepts and rejects happened, and the ring moves ran
    assert 0 < n_acc < n_dec
    expect = {0} | ({1, 2} if p_rotate > 0 else set()) | ({3} if p_trilat > 0 else set())
    assert expect <= moves and moves <= {0, 1, 2, 3}
    if p_trilat > 0:
        assert np.asarray(acc)[3].sum() > 0  # some trilateration jumps were accepted


def test_ring_proposal_without_ring_moves_is_the_gaussian_walk():
    """ring_proposal(p_rotate=0, p_reflect=0) and gaussian_site_proposal draw the same noise and
    log u from the key (only aux differs), so their JAX chains coincide."""
    model, r, fixed, lower, upper, active, x0, scales, sites = _sweep_problem(3, "gaussian_const")
    data = _sweep_data(r, fixed, lower, upper, "gaussian_const")
    args = (
        data,
        jnp.asarray(active),
        jax.random.PRNGKey(7),
        jnp.asarray(x0),
        jnp.asarray(scales)[:, None],
        jnp.asarray(sites),
    )
    a = _run_sweep(model, "random", 0.0, 0.0, 0.0, False, *args)
    b = _run_sweep(model, "random", 0.0, 0.0, 0.0, True, *args)
    np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))
    np.testing.assert_array_equal(np.asarray(a[1]).sum(0), np.asarray(b[1]).sum(0))


def test_jax_gaussian_walk_matches_numpy_reference_without_aux():
    model, r, fixed, lower, upper, active, x0, scales, sites = _sweep_problem(3, "gaussian_const")
    kernel = NumpyRangeKernel(model, r, lower, upper, directional=True, active=active)  # p_rotate = p_reflect = 0
    data = _sweep_data(r, fixed, lower, upper, "gaussian_const")
    *_, rnd = _run_sweep(
        model,
        "random",
        0.0,
        0.0,
        0.0,
        True,
        data,
        jnp.asarray(active),
        jax.random.PRNGKey(3),
        jnp.asarray(x0),
        jnp.asarray(scales)[:, None],
        jnp.asarray(sites),
    )
    site, noise, aux, log_u = (np.asarray(v, np.float64) for v in rnd)
    assert aux.shape[1] == 0
    # a pure random walk: every step that moves a node moves it by scale * noise
    for c in range(C_SWEEP):
        X = x0[:, :, c].astype(np.float64)
        for s in range(len(site)):
            i = int(site[s])
            before = X[i].copy()
            kernel.sweep(
                X,
                site[s : s + 1].astype(int),
                noise[s : s + 1, :, c],
                aux[s : s + 1, :, c],
                log_u[s : s + 1, c],
                scales,
            )
            if not np.array_equal(X[i], before):
                np.testing.assert_allclose(
                    X[i],
                    before + scales[i] * noise[s, :, c],
                    rtol=1e-12,
                    err_msg=f"chain {c} step {s}: not a random-walk move",
                )
    # and the full comparison with the JAX gaussian_site_proposal sweep
    _compare_sweeps(3, "gaussian_const", "random", 0.0, 0.0, gaussian=True)


def test_reference_kernel_delta_matches_oracles():
    """NumpyRangeKernel.local_delta == .oracle_delta == JAX local_delta (with censored readings)."""
    model, r, fixed, lower, upper, active, x0, scales, sites = _sweep_problem(0, "gaussian_sqrt")
    assert np.any(r == 0)  # the simulated network has censored readings
    data = _sweep_data(r, fixed, lower, upper, "gaussian_sqrt")
    kernel = NumpyRangeKernel(model, r, lower, upper, directional=True, active=active)
    rng = np.random.default_rng(0)
    x = x0[:, :, 0]
    for i in sites:
        new = rng.uniform(-1, 21, 2).astype(np.float32)
        a = kernel.local_delta(x.astype(float), i, new.astype(float))
        b = kernel.oracle_delta(x.astype(float), i, new.astype(float))
        assert a == pytest.approx(b, rel=1e-9, abs=1e-9)
        j = float(_delta(model, data, jnp.asarray(x), int(i), jnp.asarray(new), jnp.asarray(active)))
        assert j == pytest.approx(a, rel=1e-4, abs=1e-3)
    assert kernel.local_delta(x.astype(float), int(sites[0]), np.array([30.0, 1.0])) == -np.inf


def test_sweep_accepts_per_site_scales_of_shape_n_sites():
    model, r, fixed, lower, upper, active, x0, scales, sites = _sweep_problem(3, "gaussian_const")
    data = _sweep_data(r, fixed, lower, upper, "gaussian_const")
    args = (data, jnp.asarray(active), jax.random.PRNGKey(7), jnp.asarray(x0))
    a = _run_sweep(model, "random", 0.0, 0.0, 0.0, True, *args, jnp.asarray(scales), jnp.asarray(sites))
    b = _run_sweep(model, "random", 0.0, 0.0, 0.0, True, *args, jnp.asarray(scales)[:, None], jnp.asarray(sites))
    np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))
