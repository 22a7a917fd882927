"""Tests for sensorcal_jax.localization.range.metrics (plain NumPy / SciPy; fast, fixed seeds)."""

import json
import math

import numpy as np
import pytest
from scipy import integrate, optimize, stats

from sensorcal_jax.localization.range import metrics as M
from sensorcal_jax.models.measurement import MeasurementModel


# --------------------------------------------------------------------------
# Fisher information of one range measurement
# --------------------------------------------------------------------------
def _logpdf(model, params):
    """log p(r | d) for each model (independent of the code under test)."""
    if model == "gaussian_sqrt":
        c = params["c"]
        return lambda r, d: stats.norm.logpdf(r, d, math.sqrt(c * d))
    if model == "gaussian_const":
        s = params["sigma"]
        return lambda r, d: stats.norm.logpdf(r, d, s)
    if model == "gaussian_prop":
        k = params["k"]
        return lambda r, d: stats.norm.logpdf(r, d, k * d)
    if model == "lognormal":
        s = params["sigma_log"]
        return lambda r, d: stats.lognorm.logpdf(r, s, scale=d)
    raise ValueError(model)


def _fisher_quad(model, params, d, h=1e-5):
    """E_r[(d/dd log p(r|d))^2] by quadrature; the score is a central finite
    difference in d.  Integrates over +-12 sd of the sampling distribution."""
    lp = _logpdf(model, params)

    def integrand(r):
        score = (lp(r, d + h) - lp(r, d - h)) / (2 * h)
        return math.exp(lp(r, d)) * score**2

    if model == "lognormal":
        s = params["sigma_log"]
        lo, hi = d * math.exp(-12 * s), d * math.exp(12 * s)
    else:
        sd = {
            "gaussian_sqrt": math.sqrt(params.get("c", 1.0) * d),
            "gaussian_const": params.get("sigma", 1.0),
            "gaussian_prop": params.get("k", 1.0) * d,
        }[model]
        lo, hi = d - 12 * sd, d + 12 * sd
    val, _ = integrate.quad(integrand, lo, hi, limit=200, points=[d])
    return val


FISHER_CASES = [
    ("gaussian_sqrt", {"c": 1.0}),
    ("gaussian_sqrt", {"c": 0.3}),
    ("gaussian_const", {"sigma": 0.7}),
    ("gaussian_prop", {"k": 0.1}),
    ("gaussian_prop", {"k": 0.5}),
    ("lognormal", {"sigma_log": 0.2}),
]


@pytest.mark.parametrize("model,params", FISHER_CASES)
@pytest.mark.parametrize("d", [0.5, 2.0, 7.5])
def test_fisher_information_matches_quadrature(model, params, d):
    # quadrature + finite-difference score: accurate to ~1e-6 relative
    got = M.fisher_information_range(d, MeasurementModel(model, **params))
    assert isinstance(got, float)
    ref = _fisher_quad(model, params, d)
    assert got == pytest.approx(ref, rel=1e-4)


def test_fisher_information_gaussian_general_rule():
    # I = 1/sigma^2 + 2 (sigma'/sigma)^2 with sigma' by finite differences
    d = np.linspace(0.2, 10.0, 25)
    h = 1e-6
    sds = {
        "gaussian_sqrt": (lambda x: np.sqrt(0.4 * x), {"c": 0.4}),
        "gaussian_const": (lambda x: 0.3 + 0 * x, {"sigma": 0.3}),
        "gaussian_prop": (lambda x: 0.2 * x, {"k": 0.2}),
    }
    for model, (sd, params) in sds.items():
        dsd = (sd(d + h) - sd(d - h)) / (2 * h)
        ref = 1 / sd(d) ** 2 + 2 * (dsd / sd(d)) ** 2
        np.testing.assert_allclose(M.fisher_information_range(d, MeasurementModel(model, **params)), ref, rtol=1e-6)


def test_fisher_information_monte_carlo_lognormal():
    # MC estimate of E[score^2] with analytic score; 2e5 draws of a
    # chi2(1)-distributed quantity -> relative sd sqrt(2/2e5) = 0.3 %; tol 2 %.
    rng = np.random.default_rng(0)
    d, s = 3.0, 0.25
    r = d * np.exp(s * rng.standard_normal(200_000))
    score = (np.log(r) - np.log(d)) / (s**2 * d)
    est = np.mean(score**2)
    assert M.fisher_information_range(d, MeasurementModel("lognormal", sigma_log=s)) == pytest.approx(est, rel=0.02)


def test_fisher_information_vectorised_clamped_and_defaults():
    d = np.array([[0.0, 1e-6], [1e-3, 2.0]])
    I = M.fisher_information_range(d, MeasurementModel("gaussian_sqrt"))  # default c = 1
    assert I.shape == (2, 2)
    assert np.all(np.isfinite(I))
    # d below d_min = 1e-3 is clamped
    assert I[0, 0] == I[0, 1] == I[1, 0] == pytest.approx(1 / 1e-3 + 0.5 / 1e-6)
    assert I[1, 1] == pytest.approx(1 / 2 + 1 / 8)
    Ic = M.fisher_information_range(d, MeasurementModel("gaussian_const", sigma=2.0))
    np.testing.assert_allclose(Ic, 0.25)
    with pytest.raises(ValueError, match="kind"):
        MeasurementModel("bogus")
    # the model itself, not a kind name and parameters
    with pytest.raises(ValueError, match="MeasurementModel"):
        M.fisher_information_range(1.0, "gaussian_const")
    with pytest.raises(ValueError, match="MeasurementModel"):
        M.crlb(POS5, ANCHORS5, _full_upper(5), "gaussian_const")


# --------------------------------------------------------------------------
# CRLB
# --------------------------------------------------------------------------
ANCH = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
SENS = np.array([[3.0, 4.0], [7.0, 6.0]])
POS5 = np.vstack([ANCH, SENS])
ANCHORS5 = np.array([0, 1, 2])


def _full_upper(n):
    return np.triu(np.ones((n, n)), 1)


def test_crlb_matches_jacobian_formula():
    """J = G^T diag(I) G with G the finite-difference Jacobian of the
    measured distances w.r.t. the unknown coordinates."""
    pos = POS5
    meas = _full_upper(5)
    meas[0, 1] = meas[0, 2] = meas[1, 2] = 0  # anchor-anchor: irrelevant
    meas[3, 4] = 2.0  # two measurements of the sensor-sensor pair
    params = {"k": 0.1}
    pairs = [(i, j) for i in range(5) for j in range(5) if meas[i, j] > 0]

    def dists(theta):
        p = pos.copy()
        p[3:] = theta.reshape(2, 2)
        return np.array([np.linalg.norm(p[i] - p[j]) for i, j in pairs])

    th = pos[3:].ravel()
    h = 1e-6
    G = np.stack([(dists(th + h * e) - dists(th - h * e)) / (2 * h) for e in np.eye(4)], 1)
    dd = dists(th)
    w = np.array([meas[i, j] for i, j in pairs])
    Iv = 1 / (0.1**2 * dd**2) + 2 / dd**2
    J = G.T @ np.diag(w * Iv) @ G
    Jinv = np.linalg.inv(J)

    out = M.crlb(pos, ANCHORS5, meas, MeasurementModel("gaussian_prop", **params))
    assert out["identifiable"]
    np.testing.assert_allclose(out["fim"], J, rtol=1e-6)
    np.testing.assert_allclose(out["cov"][3], Jinv[:2, :2], rtol=1e-6)
    np.testing.assert_allclose(out["cov"][4], Jinv[2:, 2:], rtol=1e-6)
    np.testing.assert_array_equal(out["cov"][:3], 0.0)
    assert out["rmse"] == pytest.approx(math.sqrt(np.trace(Jinv) / 2), rel=1e-6)


def test_crlb_directional_vs_symmetric_weights():
    sym = M.crlb(POS5, ANCHORS5, _full_upper(5), MeasurementModel("gaussian_const", sigma=0.1))
    both = _full_upper(5) + _full_upper(5).T  # i->j and j->i: twice the data
    dirn = M.crlb(POS5, ANCHORS5, both, MeasurementModel("gaussian_const", sigma=0.1))
    twice = M.crlb(POS5, ANCHORS5, 2 * _full_upper(5), MeasurementModel("gaussian_const", sigma=0.1))
    np.testing.assert_allclose(dirn["cov"], twice["cov"], rtol=1e-10)
    np.testing.assert_allclose(dirn["cov"], sym["cov"] / 2, rtol=1e-10)
    # lower-triangle storage is the same data set as upper-triangle storage
    low = M.crlb(POS5, ANCHORS5, _full_upper(5).T, MeasurementModel("gaussian_const", sigma=0.1))
    np.testing.assert_allclose(low["cov"], sym["cov"], rtol=1e-10)


def test_crlb_vs_monte_carlo_least_squares():
    """Empirical covariance of the ML (least-squares) estimate over 2000 noise
    draws is close to the CRLB (gaussian_const, small noise -> ML efficient).

    MC error: the trace of a sample covariance from n = 2000 draws has relative
    sd <= sqrt(2/n) = 3.2 %; tolerance 10 % on the trace (> 3 sd) and 15 % on
    each sensor's 2x2 block (Frobenius, relative).
    """
    sigma = 0.05
    meas = _full_upper(5)
    meas[0, 1] = meas[0, 2] = meas[1, 2] = 0
    pairs = np.array([(i, j) for i in range(5) for j in range(5) if meas[i, j] > 0])
    bound = M.crlb(POS5, ANCHORS5, meas, MeasurementModel("gaussian_const", sigma=sigma))
    assert bound["identifiable"]

    def model_d(theta):
        p = POS5.copy()
        p[3:] = theta.reshape(2, 2)
        return np.linalg.norm(p[pairs[:, 0]] - p[pairs[:, 1]], axis=1)

    truth = SENS.ravel()
    d0 = model_d(truth)
    rng = np.random.default_rng(12345)
    n_mc = 2000
    est = np.empty((n_mc, 4))
    for t in range(n_mc):
        r = d0 + sigma * rng.standard_normal(d0.size)
        sol = optimize.least_squares(lambda th, r=r: model_d(th) - r, truth, method="lm")
        est[t] = sol.x
    C = np.cov(est, rowvar=False)
    crlb_full = np.zeros((4, 4))
    crlb_full[:2, :2] = bound["cov"][3]
    crlb_full[2:, 2:] = bound["cov"][4]
    assert np.trace(C) == pytest.approx(np.trace(bound["cov"][3] + bound["cov"][4]), rel=0.10)
    for a, blk in ((slice(0, 2), bound["cov"][3]), (slice(2, 4), bound["cov"][4])):
        assert np.linalg.norm(C[a, a] - blk) / np.linalg.norm(blk) < 0.15
    # rmse of the estimator vs the CRLB rmse (same 10 % tolerance)
    emp_rmse = math.sqrt(np.mean(np.sum((est - truth).reshape(n_mc, 2, 2) ** 2, axis=-1)))
    assert emp_rmse == pytest.approx(bound["rmse"], rel=0.10)


def test_crlb_non_identifiable_leaf_sensor():
    # sensor 4 is measured only by sensor 3 (which itself sees all anchors)
    meas = np.zeros((5, 5))
    meas[0, 3] = meas[1, 3] = meas[2, 3] = 1
    meas[3, 4] = 1
    out = M.crlb(POS5, ANCHORS5, meas, MeasurementModel("gaussian_const", sigma=0.1))
    assert out["identifiable"] is False
    assert math.isinf(out["rmse"])
    assert np.all(np.isinf(out["cov"][3:]))
    np.testing.assert_array_equal(out["cov"][:3], 0.0)
    # same with a sensor measured by only a single anchor
    meas2 = np.zeros((5, 5))
    meas2[0, 3] = meas2[1, 3] = meas2[2, 3] = meas2[0, 4] = 1
    assert M.crlb(POS5, ANCHORS5, meas2, MeasurementModel("gaussian_sqrt", c=1.0))["identifiable"] is False
    # adding a second and third anchor link to sensor 4 makes it identifiable
    meas2[1, 4] = meas2[2, 4] = 1
    assert M.crlb(POS5, ANCHORS5, meas2, MeasurementModel("gaussian_sqrt", c=1.0))["identifiable"] is True


def test_crlb_no_anchors_and_unmeasured_and_coincident():
    # no anchors: translation/rotation invariance -> singular
    out = M.crlb(POS5, np.array([], dtype=int), _full_upper(5), MeasurementModel("gaussian_const", sigma=1))
    assert out["identifiable"] is False and math.isinf(out["rmse"])
    # nothing measured
    out = M.crlb(POS5, ANCHORS5, np.zeros((5, 5)), MeasurementModel("lognormal", sigma_log=0.1))
    assert out["identifiable"] is False
    # coincident nodes must not produce nan / crash
    pos = POS5.copy()
    pos[4] = pos[3]
    out = M.crlb(pos, ANCHORS5, _full_upper(5), MeasurementModel("gaussian_prop", k=0.1))
    assert isinstance(out["identifiable"], bool)
    # all anchors: nothing to estimate
    out = M.crlb(POS5, np.arange(5), _full_upper(5), MeasurementModel("gaussian_const", sigma=1))
    assert out["identifiable"] and out["rmse"] == 0.0


# --------------------------------------------------------------------------
# per-sensor error, variance metric, coverage
# --------------------------------------------------------------------------
def test_per_sensor_error_and_variance_hand_cases():
    pos = np.array([[0.0, 0.0], [1.0, 1.0]])
    samples = np.array(
        [
            [[3.0, 0.0], [1.0, 1.0]],
            [[0.0, 4.0], [1.0, 1.0]],
        ]
    )
    np.testing.assert_allclose(M.per_sensor_error(samples, pos), [3.5, 0.0])
    # node 0: mean (1.5, 2); distances to both samples = sqrt(1.5^2 + 2^2) = 2.5
    np.testing.assert_allclose(M.variance_metric(samples), [2.5, 0.0])
    sq = np.array([[[1.0, 1.0]], [[-1.0, 1.0]], [[1.0, -1.0]], [[-1.0, -1.0]]])
    np.testing.assert_allclose(M.variance_metric(sq), [math.sqrt(2)])
    np.testing.assert_allclose(M.per_sensor_error(sq, [[1.0, 1.0]]), [(0 + 2 + 2 + math.sqrt(8)) / 4])


def test_coverage_hand_case():
    # samples at (+-1, +-1): mean 0, ddof=1 covariance diag(4/3, 4/3);
    # truth (a, 0) has Mahalanobis^2 = 3 a^2 / 4.
    # chi2(2).ppf(0.5) = 1.386, chi2(2).ppf(0.9) = 4.605
    sq = np.array([[1.0, 1.0], [-1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]])
    samples = np.repeat(sq[:, None, :], 3, axis=1)
    truth = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])  # m2 = 0.75, 3, 6.75
    np.testing.assert_array_equal(M.coverage_mask(samples, truth, 0.9), [True, True, False])
    np.testing.assert_array_equal(M.coverage_mask(samples, truth, 0.5), [True, False, False])
    s = M.localization_summary(samples, truth, [])
    assert s["coverage_90"] == pytest.approx(2 / 3)
    assert s["coverage_50"] == pytest.approx(1 / 3)


def test_coverage_singular_covariance_never_crashes():
    truth = np.array([[0.0, 0.0], [1.0, 2.0], [5.0, 5.0], [0.0, 0.0], [0.0, 0.0]])
    S = 10
    samples = np.empty((S, 5, 2))
    samples[:, 0] = [0.0, 0.0]  # point at truth -> covered
    samples[:, 1] = [1.0, 2.5]  # point away from truth -> not covered
    samples[:, 2] = [5.0, 5.0]  # point at truth
    t = np.linspace(-1, 1, S)
    samples[:, 3] = np.stack([t, 0 * t], 1)  # a segment containing the truth
    samples[:, 4] = np.stack([t, 0 * t + 0.1], 1)  # a segment off the truth
    for level in (0.5, 0.9):
        np.testing.assert_array_equal(M.coverage_mask(samples, truth, level), [True, False, True, True, False])
    # a single sample is a point too
    np.testing.assert_array_equal(M.coverage_mask(samples[:1], truth, 0.9), [True, False, True, False, False])
    s = M.localization_summary(samples, truth, [2])
    assert s["coverage_90"] == pytest.approx(0.5)
    # nan samples: not covered, no exception
    bad = samples.copy()
    bad[0, 1] = np.nan
    assert not M.coverage_mask(bad, truth, 0.9)[1]


def test_coverage_gaussian_samples_calibrated():
    """Truth and samples drawn from the same Gaussian: coverage_90 ~ 0.9,
    coverage_50 ~ 0.5.  With 600 sensors the binomial sd is 0.012 (90 %) and
    0.020 (50 %); tolerances 0.05 and 0.07 (> 3.5 sd)."""
    rng = np.random.default_rng(7)
    n, S = 600, 1000
    mu = rng.uniform(0, 50, size=(n, 2))
    A = rng.normal(size=(n, 2, 2)) * rng.uniform(0.2, 3.0, size=(n, 1, 1))
    z_truth = rng.standard_normal((n, 2))
    truth = mu + np.einsum("nij,nj->ni", A, z_truth)
    z = rng.standard_normal((S, n, 2))
    samples = mu[None] + np.einsum("nij,snj->sni", A, z)
    anchors = np.arange(0, n, 10)  # 60 anchors whose samples equal their truth
    samples[:, anchors] = truth[anchors]
    s = M.localization_summary(samples, truth, anchors)
    assert s["n_unknown"] == n - anchors.size
    assert abs(s["coverage_90"] - 0.9) < 0.05
    assert abs(s["coverage_50"] - 0.5) < 0.07


# --------------------------------------------------------------------------
# localization_summary
# --------------------------------------------------------------------------
def _small_case():
    pos = np.array([[0.0, 0.0], [10.0, 0.0], [2.0, 2.0], [5.0, 5.0]])
    samples = np.empty((2, 4, 2))
    samples[:, 0] = pos[0]
    samples[:, 1] = pos[1]
    samples[:, 2] = [[2.0, 5.0], [2.0, -1.0]]  # errors 3, 3; mean at truth
    samples[:, 3] = [[6.0, 5.0], [8.0, 5.0]]  # errors 1, 3; mean (7, 5): err 2
    return samples, pos, np.array([0, 1])


def test_localization_summary_values_and_json():
    samples, pos, anchors = _small_case()
    s = M.localization_summary(samples, pos, anchors)
    assert s["per_sensor_error"] == pytest.approx([0.0, 0.0, 3.0, 2.0])
    assert s["mean_error"] == pytest.approx(2.5)
    assert s["worst_error"] == pytest.approx(3.0)
    assert s["rmse"] == pytest.approx(math.sqrt((0 + 4) / 2))
    assert s["mean_variance_metric"] == pytest.approx((3.0 + 1.0) / 2)
    assert "crlb_rmse" not in s
    for k in ("mean_error", "worst_error", "rmse", "coverage_90", "coverage_50", "mean_variance_metric"):
        assert type(s[k]) is float
    assert all(type(x) is float for x in s["per_sensor_error"])
    back = json.loads(json.dumps(s, allow_nan=False))
    assert back == s


def test_localization_summary_crlb_forms():
    samples, pos, anchors = _small_case()
    blocks = np.array([[[1.0, 0.2], [0.2, 2.0]], [[0.5, 0.0], [0.0, 0.5]]])
    ref = math.sqrt((3.0 + 1.0) / 2)
    full = np.zeros((4, 2, 2))
    full[2:] = blocks
    for c in (blocks, full, {"cov": full, "rmse": ref, "identifiable": True}):
        s = M.localization_summary(samples, pos, anchors, crlb_cov=c)
        assert type(s["crlb_rmse"]) is float
        assert s["crlb_rmse"] == pytest.approx(ref)
        json.dumps(s)
    # straight from crlb(): agrees with crlb()['rmse']
    meas = _full_upper(4)
    b = M.crlb(pos, anchors, meas, MeasurementModel("gaussian_sqrt", c=0.5))
    s = M.localization_summary(samples, pos, anchors, crlb_cov=b)
    assert s["crlb_rmse"] == pytest.approx(b["rmse"])
    json.dumps(s)
    # non-identifiable -> inf, still serialisable with the default json settings
    meas = np.zeros((4, 4))
    meas[0, 2] = 1
    b = M.crlb(pos, anchors, meas, MeasurementModel("gaussian_sqrt", c=0.5))
    s = M.localization_summary(samples, pos, anchors, crlb_cov=b)
    assert math.isinf(s["crlb_rmse"])
    json.dumps(s)
    with pytest.raises(ValueError):
        M.localization_summary(samples, pos, anchors, crlb_cov=np.zeros((3, 2, 2)))


def test_localization_summary_identical_samples_and_bool_anchor_mask():
    samples, pos, anchors = _small_case()
    same = np.repeat(pos[None], 5, axis=0)
    same[:, 3] = [5.0, 6.0]
    mask = np.array([True, True, False, False])
    s = M.localization_summary(same, pos, mask)
    assert s["coverage_90"] == 0.5 and s["coverage_50"] == 0.5
    assert s["mean_variance_metric"] == 0.0
    assert s["per_sensor_error"] == pytest.approx([0, 0, 0, 1])
    json.dumps(s, allow_nan=False)


def test_ideal_posterior_scores_match_the_gaussian_closed_form():
    """One sensor, CRLB s^2 I, no box: mu - truth ~ N(0, s^2 I) and draws ~ N(mu, s^2 I), so
    E_i averages E|N(0, 2 s^2 I)| = s sqrt(pi) over data sets.  MC sd of the estimate from
    the spread of E_i over data sets: well inside 4.5 sd.  Thresholds far above / below the
    error give p_worst_lt = 1 / 0."""
    from sensorcal_jax.localization.range.metrics import ideal_posterior_scores

    s = 1.7
    pos = np.array([[0.0, 0.0], [10.0, 5.0]])
    cr = {"unknown": np.array([1]), "identifiable": True, "fim": np.eye(2) / s**2}
    r = ideal_posterior_scores(pos, cr, threshold=50.0, n_data=400, n_samples=400, rng=0)
    # E_i(mu) = E|mu - truth + s eps| has sd about 0.52 s over data sets
    assert abs(r["mean_error"] - s * math.sqrt(math.pi)) < 4.5 * 0.52 * s / math.sqrt(400)
    assert r["p_worst_lt"] == 1.0
    assert ideal_posterior_scores(pos, cr, threshold=0.1, n_data=50, rng=1)["p_worst_lt"] == 0.0


def test_ideal_posterior_scores_truncate_to_the_box_and_take_the_worst_sensor():
    from sensorcal_jax.localization.range.metrics import ideal_posterior_scores

    pos = np.array([[0.0, 0.0], [1.0, 1.0], [50.0, 50.0]])
    cr = {"unknown": np.array([1, 2]), "identifiable": True, "fim": np.eye(4) / 9.0}  # sd 3
    lo, hi = np.zeros((3, 2)), np.full((3, 2), 100.0)
    free = ideal_posterior_scores(pos, cr, threshold=5.0, n_data=300, rng=2)
    boxed = ideal_posterior_scores(pos, cr, lo, hi, threshold=5.0, n_data=300, rng=2)
    # sensor 1 sits in the box corner: truncation removes most of its far-side mass
    assert boxed["mean_error"] < free["mean_error"] - 0.5
    assert boxed["p_worst_lt"] > free["p_worst_lt"]
    # the worst of two sensors is scored: p(worst < 5) is below one sensor's own chance
    one = ideal_posterior_scores(
        pos, {"unknown": np.array([2]), "identifiable": True, "fim": np.eye(2) / 9.0}, threshold=5.0, n_data=300, rng=3
    )
    assert free["p_worst_lt"] < one["p_worst_lt"] - 0.1
    assert free["worst_error"] > free["mean_error"]
    nid = ideal_posterior_scores(pos, {"unknown": np.array([1, 2]), "identifiable": False, "fim": np.eye(4)})
    assert math.isnan(nid["p_worst_lt"]) and math.isnan(nid["mean_error"])
