"""Each measurement kind's pieces agree with one another (sensorcal_jax.models.measurement).

For every kind of the registry: the Fisher information is the variance of the
score of its own log density under its own sampler; log p integrates to 1 with the
censored mass; the likelihood from pair statistics is the sum of the per-reading
log densities; the range estimate the trilateration proposal uses is unbiased for
d (for log-normal: for log d) with the stated variance; the censored term is the
sampler's probability of a 0 reading.  Monte Carlo errors are stated per test.
"""

import math
import pickle
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate

from sensorcal_jax.localization.range import metrics
from sensorcal_jax.models.measurement import KINDS, REGISTRY, MeasurementModel
from sensorcal_jax.models.range import build_range_data, pair_statistics

# One non-default parameter set per kind, and a distance where truncation at 0 is
# negligible (P(r_raw <= 0) < 1e-6), so the untruncated formulas apply.
CASES = {
    "gaussian_sqrt": (MeasurementModel("gaussian_sqrt", c=1.7), 60.0),
    "gaussian_const": (MeasurementModel("gaussian_const", sigma=0.8), 6.0),
    "gaussian_prop": (MeasurementModel("gaussian_prop", k=0.15), 3.0),
    "lognormal": (MeasurementModel("lognormal", sigma_log=0.3), 3.0),
    "rss": (MeasurementModel("rss", p0=-37.0, n=2.4, sigma_db=2.0), 6.0),
}


def test_every_kind_has_a_test_case():
    assert set(CASES) == set(KINDS) == set(REGISTRY)


@pytest.mark.parametrize("kind", KINDS)
def test_model_value_semantics(kind):
    spec = REGISTRY[kind]
    default = MeasurementModel(kind)
    assert default.params == tuple((n, float(v)) for n, v in spec.params)
    m, _ = CASES[kind]
    for name, value in m.params:
        assert getattr(m, name) == value
    assert m != default and hash(m) == hash(MeasurementModel(kind, **dict(m.params)))
    assert eval(repr(m), {"MeasurementModel": MeasurementModel}) == m
    assert pickle.loads(pickle.dumps(m)) == m
    other = next(n for k in KINDS if k != kind for n, _ in REGISTRY[k].params if n not in dict(spec.params))
    with pytest.raises(AttributeError, match=other):
        getattr(m, other)
    with pytest.raises(ValueError, match="takes the parameters"):
        MeasurementModel(kind, **{other: 1.0})
    with pytest.raises(AttributeError):
        m.kind = "gaussian_const"  # frozen


def _score(m, r, d, h=1e-5):
    """d/dd log p(r | d) by a central difference of the kind's own logpdf (float64)."""
    return (m.logpdf(r, d + h, xp=np) - m.logpdf(r, d - h, xp=np)) / (2 * h)


@pytest.mark.parametrize("kind", KINDS)
def test_fisher_information_is_the_variance_of_the_score(kind):
    """I(d) = E[score^2] and E[score] = 0 under the kind's own sampler.

    MC error: n = 200000 draws; the standard errors are estimated from the draws
    (sd(score^2) / sqrt(n), about 0.3 % of I for the Gaussians); tolerance 5 se.
    """
    m, d = CASES[kind]
    n = 200_000
    r = m.sample(np.random.default_rng(11), np.full(n, d))
    s = _score(m, r, d)
    info = metrics.fisher_information_range(d, m)
    se2 = np.std(s**2) / math.sqrt(n)
    assert abs(np.mean(s**2) - info) < 5 * se2, (np.mean(s**2), info, se2)
    assert abs(np.mean(s)) < 5 * np.std(s) / math.sqrt(n)
    assert info == pytest.approx(float(m.fisher_information(d)), rel=1e-15)


@pytest.mark.parametrize("kind", KINDS)
def test_mean_and_variance_match_the_sampler(kind):
    """E[r | d], Var[r | d] against 200000 draws; se of the mean sd/sqrt(n), of the
    variance sqrt((m4 - var^2) / n), both from the draws; tolerance 5 se."""
    m, d = CASES[kind]
    n = 200_000
    r = m.sample(np.random.default_rng(12), np.full(n, d))
    mean, var = float(m.mean(d, xp=np)), float(m.variance(d, xp=np))
    dev = r - r.mean()
    assert abs(r.mean() - mean) < 5 * r.std() / math.sqrt(n)
    assert abs(r.var() - var) < 5 * math.sqrt((np.mean(dev**4) - r.var() ** 2) / n)
    if not m.log_readings:
        assert float(m.sd(d, xp=np)) ** 2 == pytest.approx(var, rel=1e-12)
    else:  # the scale is the sd of log r
        assert np.std(np.log(r)) == pytest.approx(m.sigma_log, rel=5 * math.sqrt(0.5 / n))


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("d", [0.7, 4.0])
def test_logpdf_integrates_to_one_with_the_censored_mass(kind, d):
    """int_0^inf p(r | d) dr + P(reading = 0 | d) = 1 (quadrature, ~1e-9); a dB reading (rss): int over R."""
    m, _ = CASES[kind]
    if getattr(m.spec, "real_readings", False):
        f = lambda r: math.exp(float(m.logpdf(np.float64(r), np.float64(d), xp=np)))
        mu, sd = float(m.mean(np.float64(d), xp=np)), float(m.sd(np.float64(d), xp=np))
        assert integrate.quad(f, mu - 40 * sd, mu + 40 * sd, limit=200)[0] == pytest.approx(1.0, abs=1e-7)
        assert float(m.censored_loglik(np.float64(d), np.float64(1.0), xp=np)) == 0.0
        return
    dens, _ = integrate.quad(
        lambda r: math.exp(float(m.logpdf(np.float64(r), np.float64(d), xp=np))), 0.0, np.inf, points=None, limit=200
    )
    cens = math.exp(float(m.censored_loglik(np.float64(d), np.float64(1.0), xp=np)))
    if m.log_readings:
        assert cens == 1.0  # no censored term: log P = 0 contributes nothing
        assert dens == pytest.approx(1.0, abs=1e-7)
    else:
        assert float(m.logpdf(np.float64(0.0), np.float64(d), xp=np)) == pytest.approx(math.log(cens), rel=1e-12)
        assert dens + cens == pytest.approx(1.0, abs=1e-7)


@pytest.mark.parametrize("kind", KINDS)
def test_pair_likelihood_from_statistics_is_the_sum_over_readings(kind):
    m, d0 = CASES[kind]
    rng = np.random.default_rng(3)
    for w in (1, 2, 3):
        d = d0 * rng.uniform(0.5, 1.5)
        r = m.sample(rng, np.full(w, d0))
        v = np.log(r) if m.log_readings else r
        lsum = np.sum(np.log(r)) if m.log_readings else 0.0
        stats = (float(w), v.mean(), np.sum((v - v.mean()) ** 2), lsum)
        want = np.sum(m.logpdf(r, np.full(w, d), xp=np))
        assert float(m.pair_loglik(d, *stats, xp=np)) == pytest.approx(want, rel=1e-12)
        got32 = m.pair_loglik(jnp.float32(d), *(jnp.float32(x) for x in stats), xp=jnp)
        assert float(got32) == pytest.approx(want, rel=1e-5, abs=1e-5)


@pytest.mark.parametrize("kind", KINDS)
def test_pair_statistics_are_the_kinds_readings(kind):
    """The dense statistics the model sums: of r for the Gaussians (0 = censored), of log r for log-normal."""
    m, d = CASES[kind]
    r = np.array([[np.nan, d, 0.0], [1.1 * d, np.nan, np.nan], [np.nan, 2.0, np.nan]])
    if m.log_readings:
        with pytest.raises(ValueError, match="impossible"):
            pair_statistics(r, True, m.log_readings)
        with pytest.raises(ValueError, match="impossible"):
            build_range_data(r, np.zeros(3, bool), np.zeros((3, 2)), np.ones((3, 2)), lognormal=True)
        r[0, 2] = 0.5
    st = pair_statistics(r, True, m.log_readings)
    f = np.log if m.log_readings else (lambda x: x)
    assert st.w[0, 1] == st.w[1, 0] == 2 and st.rbar[0, 1] == pytest.approx((f(d) + f(1.1 * d)) / 2)
    assert st.q[0, 1] == pytest.approx((f(1.1 * d) - f(d)) ** 2 / 2)
    assert st.lsum[0, 1] == pytest.approx(np.log(d) + np.log(1.1 * d) if m.log_readings else 0.0)
    assert st.cens[0, 2] == (0 if m.log_readings else 1) and st.w[0, 2] == (1 if m.log_readings else 0)


@pytest.mark.parametrize("kind", KINDS)
def test_range_estimate_is_unbiased_with_its_stated_variance(kind):
    """rho from w = 2 readings of a pair: E[rho] = d for the Gaussians, E[log rho] = log d for
    log-normal and rss (se sd/sqrt(M), tolerance 5 se); the stated var = sd(rho)^2 / w is within 5 % of
    Var(rho) (its plug-in bias here: 0 for gaussian_sqrt/const, k^2/w = 1.1 % for gaussian_prop,
    about 2.3 % for log-normal, about 1 % for rss at 2 dB; the sample variance's MC error sqrt(2/M) = 0.7 %)."""
    m, d = CASES[kind]
    M, w = 40_000, 2
    r = m.sample(np.random.default_rng(5), np.full((M, w), d))
    in_log = m.log_readings or getattr(m.spec, "real_readings", False)  # rss: rho = 10^((p0 - rbar) / 10 n)
    rbar = np.mean(np.log(r) if m.log_readings else r, axis=1)
    rho, var = m.range_estimate(rbar, np.full(M, float(w)), xp=np)
    centre = np.log(rho) if in_log else rho
    target = math.log(d) if in_log else d
    assert abs(centre.mean() - target) < 5 * centre.std() / math.sqrt(M)
    assert np.mean(var) == pytest.approx(np.var(rho), rel=0.05)
    rho32, var32 = m.range_estimate(jnp.asarray(rbar[:50], jnp.float32), jnp.full(50, float(w)), xp=jnp)
    np.testing.assert_allclose(np.asarray(rho32), rho[:50], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(var32), var[:50], rtol=1e-4)


@pytest.mark.parametrize(
    "model, d",
    [
        (MeasurementModel("gaussian_sqrt", c=1.7), 1.0),
        (MeasurementModel("gaussian_const", sigma=0.8), 0.5),
        (MeasurementModel("gaussian_prop", k=0.6), 2.0),
    ],
)
def test_censored_term_is_the_samplers_probability_of_zero(model, d):
    """exp(censored_loglik(d, 1)) = P(sample == 0); binomial se sqrt(p(1-p)/n), n = 200000, tolerance 5 se."""
    n = 200_000
    p = math.exp(float(model.censored_loglik(np.float64(d), np.float64(1.0), xp=np)))
    assert 0.03 < p < 0.4
    zeros = np.mean(model.sample(np.random.default_rng(7), np.full(n, d)) == 0.0)
    assert abs(zeros - p) < 5 * math.sqrt(p * (1 - p) / n)
    two = float(model.censored_loglik(np.float64(d), np.float64(2.0), xp=np))
    assert two == pytest.approx(2 * math.log(p), rel=1e-12)
    assert float(model.censored_loglik(np.float64(d), np.float64(0.0), xp=np)) == 0.0


def test_crlb_takes_the_model():
    pos = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [4.0, 3.0]])
    meas = np.triu(np.ones((4, 4)), 1)
    for kind in KINDS:
        m, _ = CASES[kind]
        out = metrics.crlb(pos, [0, 1, 2], meas, m)
        # one sensor: J = sum over anchors of I(d) u u^T
        diff = pos[3] - pos[:3]
        dist = np.linalg.norm(diff, axis=1)
        u = diff / dist[:, None]
        J = np.einsum("a,ai,aj->ij", m.fisher_information(dist), u, u)
        np.testing.assert_allclose(out["fim"], J, rtol=1e-12)
        np.testing.assert_allclose(out["cov"][3], np.linalg.inv(J), rtol=1e-10)


def test_metrics_and_measurement_import_no_jax():
    code = (
        "import sys, sensorcal_jax.localization.range.metrics, sensorcal_jax.models.measurement; "
        "assert 'jax' not in sys.modules, 'jax imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
