"""localization.robot.metrics: generalized Hausdorff distance (against a loop reference), its within-cloud
calibration (Table 7.2), rigid alignment and credible-ellipse coverage."""

import numpy as np
import pytest
from scipy.spatial.distance import directed_hausdorff
from scipy.stats import chi2
from scipy.stats import f as fdist

from sensorcal_jax.localization.robot.metrics import (
    aligned_rmse,
    apply_rigid,
    ellipse_coverage,
    ellipse_inside,
    hausdorff_quantile,
    hausdorff_score,
    mahalanobis2,
    rigid_align,
    sample_ellipse_coverage,
    squared_error,
    within_cloud_calibration,
)


def _hausdorff_loop(A, B, q):
    """Plain reference: for each a the smallest distance to any b, then the q-quantile."""
    mins = []
    for a in A:
        best = np.inf
        for b in B:
            best = min(best, float(np.sqrt(np.sum((a - b) ** 2))))
        mins.append(best)
    return float(np.quantile(mins, q))


@pytest.mark.parametrize("q", [0.0, 0.5, 0.95, 1.0])
def test_hausdorff_matches_loop_reference(q):
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(60, 6)), rng.normal(0.3, 1.5, size=(45, 6))
    assert hausdorff_quantile(A, B, q) == pytest.approx(_hausdorff_loop(A, B, q), rel=1e-12)
    sym = max(_hausdorff_loop(A, B, q), _hausdorff_loop(B, A, q))
    assert hausdorff_quantile(A, B, q, symmetric=True) == pytest.approx(sym, rel=1e-12)


def test_hausdorff_directed_and_q1_is_scipy():
    rng = np.random.default_rng(1)
    A, B = rng.normal(size=(200, 6)), rng.normal(size=(150, 6)) * 0.2  # B is a tight core inside A
    assert hausdorff_quantile(A, B, 1.0) == pytest.approx(directed_hausdorff(A, B)[0], rel=1e-12)
    assert hausdorff_quantile(B, A, 1.0) == pytest.approx(directed_hausdorff(B, A)[0], rel=1e-12)
    assert hausdorff_quantile(B, A) < hausdorff_quantile(A, B)  # directed: not symmetric
    # sensor-map clouds (S, n, 2) are flattened to (S, 2n)
    C = rng.normal(size=(40, 3, 2))
    assert hausdorff_quantile(C, B[:, :6].reshape(-1, 3, 2)) == hausdorff_quantile(C.reshape(40, 6), B)


def test_hausdorff_bad_input():
    with pytest.raises(ValueError, match="sample dimension"):
        hausdorff_quantile(np.zeros((5, 6)), np.zeros((5, 4)))
    with pytest.raises(ValueError, match="q must"):
        hausdorff_quantile(np.zeros((5, 2)), np.zeros((5, 2)), q=1.5)
    with pytest.raises(ValueError, match="A: non-finite"):
        hausdorff_quantile(np.full((5, 2), np.nan), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="fewer than M \\* N"):
        within_cloud_calibration(np.zeros((100, 6)), M=5, N=480)


def test_within_cloud_calibration_pairs():
    rng = np.random.default_rng(2)
    c = rng.normal(size=(5 * 480 + 7, 6))
    mu, sigma, values = within_cloud_calibration(c, M=5, N=480, seed=3)
    assert values.shape == (10,)  # "10 comparisons" for M = 5: unordered pairs
    assert mu == pytest.approx(values.mean()) and sigma == pytest.approx(values.std(ddof=1))
    # reproducible from the seed, different for another seed
    assert np.array_equal(values, within_cloud_calibration(c, seed=3)[2])
    assert not np.array_equal(values, within_cloud_calibration(c, seed=4)[2])


def test_score_same_distribution_small_shifted_large():
    """Null: clouds from one Gaussian.  d and the 10 calibration values are (dependent) draws of one
    distribution, so z behaves roughly like |t_9| * sqrt(1.1): P(z > 3) ~ 2%, P(z > 4.5) ~ 0.2% per cloud.
    Over 12 independent null clouds we assert every z < 4.5 (P(fail) ~ 2.5%) and at least 10 have z < 3
    (P(fail) ~ 0.2%); the seeds are fixed, so the run is deterministic."""
    rng = np.random.default_rng(5)
    zs = []
    for s in range(12):
        control, other = rng.normal(size=(2400, 6)), rng.normal(size=(480, 6))
        zs.append(hausdorff_score(control, other, seed=s)["z"])
    zs = np.array(zs)
    assert zs.max() < 4.5 and np.sum(zs < 3) >= 10, zs
    control, other = rng.normal(size=(2400, 6)), rng.normal(size=(480, 6))
    assert hausdorff_score(control, other + 1.0)["z"] > 10  # shifted by 1 sd in every coordinate
    assert hausdorff_score(control, 3.0 * other)["z"] > 10  # too wide
    assert hausdorff_score(control, 0.3 * other)["z"] > 10  # too concentrated: d falls below mu
    r = hausdorff_score(control, other + 1.0)
    assert r["distance"] > r["mu"] and r["z"] == pytest.approx(abs(r["distance"] - r["mu"]) / r["sigma"])
    with pytest.raises(ValueError, match="other has 100 samples"):
        hausdorff_score(control, other[:100])


def _random_rotation(rng, D):
    Q, R = np.linalg.qr(rng.normal(size=(D, D)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


@pytest.mark.parametrize("D", [2, 3])
def test_rigid_align_exact_and_proper(D):
    rng = np.random.default_rng(10 + D)
    for _ in range(20):
        est = rng.normal(size=(7, D)) * 5
        Rt, tt = _random_rotation(rng, D), rng.normal(size=D) * 10
        truth = est @ Rt.T + tt
        R, t = rigid_align(est, truth)
        assert np.allclose(R, Rt, atol=1e-10) and np.allclose(t, tt, atol=1e-9)
        assert aligned_rmse(est, truth) < 1e-9
        # a mirror image is best fitted by a reflection, which must not be returned
        mirror = truth * np.r_[-1.0, np.ones(D - 1)]
        R, t = rigid_align(est, mirror)
        assert np.linalg.det(R) == pytest.approx(1.0) and np.allclose(R.T @ R, np.eye(D))
        assert aligned_rmse(est, mirror) > 0.1


def test_rigid_align_weights_and_apply_to_clouds():
    rng = np.random.default_rng(3)
    est = rng.normal(size=(6, 2))
    th = 0.7
    Rt = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    truth = est @ Rt.T + [3.0, -1.0]
    truth[5] += 50.0  # an outlier with zero weight does not move the fit
    R, t = rigid_align(est, truth, weights=np.r_[np.ones(5), 0.0])
    assert np.allclose(R, Rt, atol=1e-10) and np.allclose(t, [3.0, -1.0], atol=1e-10)
    cloud = rng.normal(size=(10, 6, 2))
    out = apply_rigid(cloud, R, t)
    assert np.allclose(out[4], cloud[4] @ R.T + t)
    with pytest.raises(ValueError, match="weights"):
        rigid_align(est, truth, weights=np.zeros(6))
    with pytest.raises(ValueError, match="truth must have shape"):
        rigid_align(est, truth[:, :1])


def _random_gaussians(rng, n):
    mean = rng.normal(size=(n, 2)) * 10
    A = rng.normal(size=(n, 2, 2))
    cov = A @ np.swapaxes(A, 1, 2) + 0.05 * np.eye(2)
    return mean, cov


def test_mahalanobis_and_ellipse_coverage_gaussian():
    """Truth drawn from each sensor's stated Gaussian lies in its 95% ellipse with probability 0.95:
    over n = 4000 sensors the fraction has binomial sd sqrt(0.95 * 0.05 / 4000) = 0.0034; we allow 4 sd."""
    rng = np.random.default_rng(4)
    n = 4000
    mean, cov = _random_gaussians(rng, n)
    truth = mean + np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.normal(size=(n, 2)))
    m2 = mahalanobis2(mean, cov, truth)
    k = 7
    assert m2[k] == pytest.approx((truth[k] - mean[k]) @ np.linalg.inv(cov[k]) @ (truth[k] - mean[k]))
    assert np.array_equal(ellipse_inside(mean, cov, truth), m2 < chi2.ppf(0.95, 2))
    sd = np.sqrt(0.95 * 0.05 / n)
    assert abs(ellipse_coverage(mean, cov, truth, 0.95) - 0.95) < 4 * sd
    assert abs(ellipse_coverage(mean, cov, truth, 0.5) - 0.5) < 4 * np.sqrt(0.25 / n)
    assert ellipse_coverage(mean, 0.25 * cov, truth) < 0.95 - 10 * sd  # overconfident ellipses undercover


def test_sample_ellipse_coverage():
    """Ellipses from S = 200 samples per sensor: with the sample covariance the coverage of a new draw is
    exactly P(F(2, S-2) < chi2_95 / c), c = 2 (S+1)(S-1) / (S (S-2)) (Hotelling), 0.947 here; n = 2000
    sensors give a binomial sd of 0.005; we allow 4 sd."""
    rng = np.random.default_rng(6)
    n, S = 2000, 200
    mean, cov = _random_gaussians(rng, n)
    L = np.linalg.cholesky(cov)
    samples = mean + np.einsum("nij,snj->sni", L, rng.normal(size=(S, n, 2)))
    truth = mean + np.einsum("nij,nj->ni", L, rng.normal(size=(n, 2)))
    c = 2 * (S + 1) * (S - 1) / (S * (S - 2))
    expected = fdist.cdf(chi2.ppf(0.95, 2) / c, 2, S - 2)
    got = sample_ellipse_coverage(samples, truth, 0.95)
    assert abs(got - expected) < 4 * np.sqrt(expected * (1 - expected) / n)
    shifted = sample_ellipse_coverage(samples + 3 * np.sqrt(cov[:, 0, 0])[:, None], truth)
    assert shifted < 0.5
    with pytest.raises(ValueError, match="samples must have shape"):
        sample_ellipse_coverage(samples[:2], truth)


def test_squared_error():
    per, total = squared_error([[0.0, 0.0], [1.0, 1.0]], [[3.0, 4.0], [1.0, 2.0]])
    assert np.allclose(per, [25.0, 1.0]) and total == 26.0
    with pytest.raises(ValueError, match="same n points"):
        squared_error(np.zeros((2, 2)), np.zeros((3, 2)))
