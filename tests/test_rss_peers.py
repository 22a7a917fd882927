"""The RSS peers (localization.range.rss_peers) and the RSS simulator (sim.rss_network), against independent
references: a dense CRLB (finite-difference Jacobian, explicit block covariance), Patwari's closed form, Monte
Carlo moments of the simulator, a brute-force grid for the ML fit, exact MDS on noiseless readings, and the
real Utah44 network (skipped when ``../shared/data/utah44`` is not beside the repository).

The simulator returns an ``RSSProblem`` (``sensorcal_jax.io.rss``, written on another branch): its tests skip
until that module is there; everything else runs on plain arrays or a local stand-in with the same fields.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from sensorcal_jax.localization.range import rss_peers as rp

UTAH = Path(__file__).resolve().parents[2] / "shared" / "data" / "utah44"
needs_utah = pytest.mark.skipif(not (UTAH / "means.txt").is_file(), reason=f"Utah44 data not found at {UTAH}")


@dataclass(frozen=True)
class _Problem:
    """The fields of ``RSSProblem`` the peers read (a stand-in: the real class lands from another branch)."""

    tx: np.ndarray
    rx: np.ndarray
    rss_db: np.ndarray
    anchors: np.ndarray
    anchor_positions: np.ndarray
    truth: np.ndarray | None = None

    @property
    def n_nodes(self):
        return self.anchors.size


def _problem(tx, rx, y, anchors, truth):
    return _Problem(tx, rx, y, anchors, np.where(anchors[:, None], truth, np.nan), truth)


def _sim():
    pytest.importorskip("sensorcal_jax.io.rss", reason="RSSProblem (sensorcal_jax.io.rss) lands from another branch")
    from sensorcal_jax.sim import rss_network

    return rss_network


def _all_links(n_nodes, repeats=1):
    i, j = np.nonzero(~np.eye(n_nodes, dtype=bool))
    return np.repeat(i, repeats), np.repeat(j, repeats)


def _mean(pos, tx, rx, p0, n):
    return p0 - 10.0 * n * np.log10(np.linalg.norm(pos[tx] - pos[rx], axis=1))


def _rmse(X, truth, anchors):
    u = ~anchors
    return float(np.sqrt(np.mean(np.sum((X[u] - truth[u]) ** 2, 1))))


# ---------------------------------------------------------------- CRLB


def _dense_fim(pos, anchors, tx, rx, n, sigma, rho, shared, nuisance=False, h=1e-5):
    """J^T Sigma^-1 J: J by central differences of the readings' means over the unknown coordinates (and
    (P0, n) with ``nuisance``), Sigma the explicit M x M covariance (rho sigma^2 within a group)."""
    free = np.flatnonzero(~anchors)
    cols = []
    for a in free:
        for k in (0, 1):
            up, dn = pos.copy(), pos.copy()
            up[a, k] += h
            dn[a, k] -= h
            cols.append((_mean(up, tx, rx, 0.0, n) - _mean(dn, tx, rx, 0.0, n)) / (2 * h))
    if nuisance:
        cols += [np.ones(tx.size), -10.0 * np.log10(np.linalg.norm(pos[tx] - pos[rx], axis=1))]
    J = np.stack(cols, 1)
    N = pos.shape[0]
    key = np.minimum(tx, rx) * N + np.maximum(tx, rx) if shared else tx * N + rx
    Sigma = sigma**2 * ((1.0 - rho) * np.eye(tx.size) + rho * (key[:, None] == key[None, :]))
    return J.T @ np.linalg.inv(Sigma) @ J


def _random_readings(rng, n_nodes, n_links, max_repeats=3):
    """Random directed links (some pairs one way only), each read 1..max_repeats times."""
    i, j = _all_links(n_nodes)
    pick = rng.choice(i.size, n_links, replace=False)
    reps = rng.integers(1, max_repeats + 1, n_links)
    return np.repeat(i[pick], reps), np.repeat(j[pick], reps)


@pytest.mark.parametrize("shared", [True, False])
@pytest.mark.parametrize("rho", [0.0, 0.6])
def test_crlb_equals_the_dense_reference(rho, shared):
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 10, (7, 2))
    anchors = np.zeros(7, bool)
    anchors[[0, 3, 5]] = True
    tx, rx = _random_readings(rng, 7, 30)
    out = rp.crlb_rss(pos, anchors, tx, rx, 2.7, 4.0, rho, shared)
    F = _dense_fim(pos, anchors, tx, rx, 2.7, 4.0, rho, shared)
    np.testing.assert_allclose(out["fim"], F, rtol=1e-6, atol=1e-9)
    C = np.linalg.inv(F)
    free = np.flatnonzero(~anchors)
    for a, node in enumerate(free):
        np.testing.assert_allclose(out["cov"][node], C[2 * a : 2 * a + 2, 2 * a : 2 * a + 2], rtol=1e-5)
    assert np.all(np.isnan(out["cov"][anchors]))
    assert out["identifiable"]
    assert out["crlb_rmse"] == pytest.approx(np.sqrt(np.trace(C) / free.size), rel=1e-5)


def test_crlb_rho0_is_patwaris_closed_form():
    """Patwari et al. 2003: F = b^2 sum over readings of (x_i - x_j)(x_i - x_j)^T / d^4 in the blocks (i, i),
    (j, j) and minus it in (i, j), b = 10 n / (sigma ln 10); shared or not makes no difference at rho = 0."""
    rng = np.random.default_rng(4)
    pos = rng.uniform(0, 10, (8, 2))
    anchors = np.zeros(8, bool)
    anchors[[1, 2, 6]] = True
    tx, rx = _random_readings(rng, 8, 35)
    n, sigma = 2.2, 6.0
    b2 = (10 * n / (sigma * np.log(10))) ** 2
    F = np.zeros((16, 16))
    for i, j in zip(tx, rx):
        v = pos[i] - pos[j]
        B = b2 * np.outer(v, v) / (v @ v) ** 2
        for a, c, s in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
            F[2 * a : 2 * a + 2, 2 * c : 2 * c + 2] += s * B
    free = np.flatnonzero(~anchors)
    idx = np.ravel([[2 * a, 2 * a + 1] for a in free])
    for shared in (True, False):
        np.testing.assert_allclose(rp.crlb_rss(pos, anchors, tx, rx, n, sigma, 0.0, shared)["fim"], F[np.ix_(idx, idx)])


def test_crlb_of_an_unidentified_node():
    pos = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0], [2.0, 2.0]])
    out = rp.crlb_rss(pos, np.array([1, 1, 1, 0], bool), np.array([3]), np.array([0]), 2.0, 4.0)
    assert not out["identifiable"] and out["crlb_rmse"] == np.inf and np.isnan(out["cov"]).all()


# ---------------------------------------------------------------- simulator


@pytest.mark.parametrize("nu", [None, 8.0])
def test_sample_rss_moments(nu):
    """Over K draws on one layout (20 nodes, every directed link twice): E r^2 = sigma^2 s, E r_a r_b = rho
    sigma^2 s for two readings of a pair (opposite directions, or repeats of one direction), s = nu / (nu - 2)
    under the Student-t option (1 without), and the OLS slope on -10 log10 d is unbiased for n.  Each statistic
    is averaged over the draws and must lie within 4 Monte Carlo standard errors (their sd / sqrt(K))."""
    sim = _sim()
    rng = np.random.default_rng(0)
    pos = sim.place_nodes(rng, 20, (14.0, 13.0), min_separation=0.5)
    tx, rx = _all_links(20, repeats=2)
    p0, n, sigma, rho, K = -37.0, 2.4, 5.4, 0.6, 150
    s = 1.0 if nu is None else nu / (nu - 2)
    mu = _mean(pos, tx, rx, p0, n)
    A = np.stack([np.ones(tx.size), -10 * np.log10(np.linalg.norm(pos[tx] - pos[rx], axis=1))], 1)
    first, second = np.arange(0, tx.size, 2), np.arange(1, tx.size, 2)  # the two repeats of each link
    rev = {(a, b): k for k, (a, b) in enumerate(zip(tx[first], rx[first]))}
    fwd = np.array([k for k, (a, b) in enumerate(zip(tx[first], rx[first])) if a < b])
    back = np.array([rev[(rx[first][k], tx[first][k])] for k in fwd])
    stats = []
    for _ in range(K):
        r = sim.sample_rss(rng, pos, tx, rx, p0, n, sigma, rho, nu=nu) - mu
        slope = np.linalg.lstsq(A, r + mu, rcond=None)[0][1]
        across = np.mean(r[first][fwd] * r[first][back])
        within = np.mean(r[first] * r[second])
        stats.append([np.mean(r * r), across, within, slope])
    stats = np.array(stats)
    target = np.array([sigma**2 * s, rho * sigma**2 * s, rho * sigma**2 * s, n])
    se = stats.std(0, ddof=1) / np.sqrt(K)
    assert np.all(np.abs(stats.mean(0) - target) < 4 * se), (stats.mean(0), target, se)


def test_sample_rss_gains_add_exactly():
    sim = _sim()
    pos = np.random.default_rng(1).uniform(0, 10, (6, 2))
    tx, rx = _all_links(6)
    gt, gr = np.arange(6.0), -0.5 * np.arange(6.0)
    a = sim.sample_rss(np.random.default_rng(5), pos, tx, rx, -40.0, 2.0, 3.0, 0.5)
    b = sim.sample_rss(np.random.default_rng(5), pos, tx, rx, -40.0, 2.0, 3.0, 0.5, gt, gr)
    np.testing.assert_allclose(b - a, gt[tx] + gr[rx])


def test_simulate_rss_network_layouts():
    sim = _sim()
    p = sim.simulate_rss_network(2, n_nodes=20, repeats=3)
    assert p.n_nodes == 20 and p.n_readings == 20 * 19 * 3 and p.n_anchors == 4
    np.testing.assert_array_equal(p.anchor_positions[:4], [[0, 0], [14, 0], [14, 13], [0, 13]])
    assert np.all(np.isnan(p.anchor_positions[4:]))
    d = np.linalg.norm(p.truth[:, None] - p.truth[None], axis=2) + 1e9 * np.eye(20)
    assert d.min() >= 0.5 and np.all((p.truth >= 0) & (p.truth <= [14, 13]))
    q = sim.simulate_rss_network(2, n_nodes=30, anchors=5, sensing_range=6.0)
    assert q.n_anchors == 5 and np.all(np.linalg.norm(q.truth[q.tx] - q.truth[q.rx], axis=1) <= 6.0)
    np.testing.assert_array_equal(sim.simulate_rss_network(2, n_nodes=20, repeats=3).rss_db, p.rss_db)
    with pytest.raises(ValueError, match="3 <= k"):
        sim.simulate_rss_network(0, anchors=2)


def test_fit_channel_recovers_the_simulated_channel():
    """100 nodes, every directed link once (9,900 readings), K = 20 draws on one layout: the mean of each
    estimate (P0, n, sigma, rho) over the draws is within 4 Monte Carlo standard errors of the truth."""
    sim = _sim()
    rng = np.random.default_rng(7)
    pos = sim.place_nodes(rng, 100, (30.0, 30.0), min_separation=0.5)
    tx, rx = _all_links(100)
    truth, K = dict(p0=-37.0, n=2.4, sigma=5.4, rho=0.6), 20
    est = []
    for _ in range(K):
        y = sim.sample_rss(rng, pos, tx, rx, truth["p0"], truth["n"], truth["sigma"], truth["rho"])
        fit = rp.fit_channel(tx, rx, y, pos)
        est.append([fit[k] for k in truth])
    est = np.array(est)
    se = est.std(0, ddof=1) / np.sqrt(K)
    assert np.all(np.abs(est.mean(0) - list(truth.values())) < 4 * se), (est.mean(0), se)


# ---------------------------------------------------------------- peers


def test_fit_channel_masks_and_anchor_fallback():
    rng = np.random.default_rng(2)
    pos = rng.uniform(0, 10, (6, 2))
    tx, rx = _all_links(6)
    y = _mean(pos, tx, rx, -40.0, 3.0)
    fit = rp.fit_channel(tx, rx, y, pos, np.isin(tx, [0, 1, 2]) & np.isin(rx, [0, 1, 2]))
    assert fit["p0"] == pytest.approx(-40.0) and fit["n"] == pytest.approx(3.0) and fit["n_readings"] == 6
    two = np.zeros(6, bool)
    two[[0, 4]] = True  # two anchors: one distance, the slope not identified
    ch = rp.anchor_channel(_problem(tx, rx, y, two, pos))
    d = np.linalg.norm(pos[0] - pos[4])
    assert ch["method"] == "fallback" and ch["n"] == 2.0 and ch["p0"] == pytest.approx(y[tx == 0][3] + 20 * np.log10(d))
    assert rp.anchor_channel(_problem(tx, rx, y, np.arange(6) < 3, pos))["method"] == "fit"


def test_rss_distances_average_both_directions_and_repeats():
    tx, rx, y = np.array([0, 1, 1, 0]), np.array([1, 0, 0, 2]), np.array([-40.0, -42.0, -44.0, -50.0])
    D = rp.rss_distances(tx, rx, y, -30.0, 2.0, 4)
    assert D[0, 1] == D[1, 0] == pytest.approx(10 ** ((-30 + 42) / 20)) and D[0, 2] == pytest.approx(10**1.0)
    assert np.isnan(D[0, 3]) and np.isnan(D[1, 2]) and np.isnan(D[0, 0])


def test_mds_map_on_noiseless_readings_is_exact():
    rng = np.random.default_rng(8)
    pos = rng.uniform(0, 14, (25, 2))
    anchors = np.arange(25) < 4
    tx, rx = _all_links(25)
    y = _mean(pos, tx, rx, -37.0, 2.4) + 1e-9 * rng.standard_normal(tx.size)
    X = rp.mds_map_rss(_problem(tx, rx, y, anchors, pos), dict(p0=-37.0, n=2.4))
    np.testing.assert_allclose(X, pos, atol=1e-5)


def test_rss_ml_equals_a_brute_force_grid():
    """3 anchors, 1 unknown, 12 directed links read 3 times: the ML optimum is the minimum over a 0.02 m grid of
    the cost with (P0, n) profiled out by linear least squares at each grid point."""
    rng = np.random.default_rng(11)
    pos = np.array([[0.0, 0.0], [10.0, 0.0], [1.0, 9.0], [6.0, 4.0]])
    anchors = np.array([True, True, True, False])
    tx, rx = _all_links(4, repeats=3)
    y = _mean(pos, tx, rx, -40.0, 2.5) + 2.0 * rng.standard_normal(tx.size)
    x0 = pos.copy()
    x0[3] = pos[:3].mean(0)
    ml = rp.rss_ml(_problem(tx, rx, y, anchors, pos), x0, dict(p0=-30.0, n=2.0))
    step = 0.02
    gx, gy = np.meshgrid(np.arange(2, 10, step), np.arange(0, 8, step))
    grid = np.stack([gx.ravel(), gy.ravel()], 1)
    P = np.broadcast_to(pos, (grid.shape[0], 4, 2)).copy()
    P[:, 3] = grid
    x = -10 * np.log10(np.linalg.norm(P[:, tx] - P[:, rx], axis=2))  # (G, M)
    xm, ym = x.mean(1, keepdims=True), y.mean()
    slope = ((x - xm) @ (y - ym)) / np.sum((x - xm) ** 2, 1)
    resid = (y - ym) - slope[:, None] * (x - xm)
    cost = np.sum(resid**2, 1)
    best = grid[np.argmin(cost)]
    assert ml["success"]
    assert np.max(np.abs(ml["positions"][3] - best)) <= step
    assert 2 * ml["cost"] <= cost.min() + 1e-6
    assert ml["n"] == pytest.approx(slope[np.argmin(cost)], abs=0.05)
    np.testing.assert_array_equal(ml["positions"][:3], pos[:3])


def test_rss_ml_attains_the_crlb():
    """44 nodes (4 corner anchors), sigma = 1 dB, rho = 0.6, K = 30 noise draws on one layout, the ML started at
    the truth (efficiency, not initialisation): the mean over the draws of the squared error against the bound
    with (P0, n) unknown too (the dense reference with the two nuisance columns: the ML estimates them; the
    known-channel ``crlb_rss`` is ~3 % below it).  Every pair is read once each way, so the equal-weight fit is
    the GLS one and efficient to first order.  Tolerance: 4 Monte Carlo standard errors plus 0.05 for the ML's
    second-order excess, which grows as (sigma / n)^2 (measured off-line with 300 draws on 30 nodes: MSE / bound
    1.03 +- 0.02 at 0.25 dB, 1.10 +- 0.03 at 2 dB; 200 draws here: 1.06 +- 0.03)."""
    sim = _sim()
    sigma = 1.0
    p = sim.simulate_rss_network(0, n_nodes=44, sigma_db=sigma)
    rng, K = np.random.default_rng(1), 30
    mse = []
    for _ in range(K):
        y = sim.sample_rss(rng, p.truth, p.tx, p.rx, -37.0, 2.4, sigma, 0.6)
        X = rp.rss_ml_arrays(p.tx, p.rx, y, p.anchors, p.anchor_positions, p.truth, -37.0, 2.4)["positions"]
        mse.append(np.mean(np.sum((X[~p.anchors] - p.truth[~p.anchors]) ** 2, 1)))
    F = _dense_fim(p.truth, p.anchors, p.tx, p.rx, 2.4, sigma, 0.6, True, nuisance=True)
    bound = np.trace(np.linalg.inv(F)[:-2, :-2]) / (~p.anchors).sum()
    known = rp.crlb_rss(p.truth, p.anchors, p.tx, p.rx, 2.4, sigma, 0.6)["crlb_rmse"] ** 2
    ratio, se = np.mean(mse) / bound, np.std(mse, ddof=1) / np.sqrt(K) / bound
    print(f"ML MSE / CRLB: {ratio:.3f} +- {se:.3f} (known-channel bound {known / bound:.3f} of it)")
    assert known <= bound and abs(ratio - 1.0) < 4 * se + 0.05


# ---------------------------------------------------------------- Utah44


@needs_utah
def test_utah44_oracle_channel_and_the_ml_peer():
    from scipy.io import loadmat

    truth = loadmat(UTAH / "deviceLocs.mat")["deviceLocs"].astype(float)
    Y = np.loadtxt(UTAH / "means.txt")
    N = truth.shape[0]
    tx, rx = _all_links(N)  # row = transmitter, column = receiver, no diagonal
    y = Y[tx, rx]
    oracle = rp.fit_channel(tx, rx, y, truth)
    assert 2.2 <= oracle["n"] <= 2.6 and 5.0 <= oracle["sigma"] <= 5.8 and 0.5 <= oracle["rho"] <= 0.7, oracle
    lo, hi = truth.min(0), truth.max(0)
    corners = [[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]
    anchors = np.zeros(N, bool)
    anchors[[int(np.argmin(np.linalg.norm(truth - c, axis=1))) for c in corners]] = True
    p = _problem(tx, rx, y, anchors, truth)
    ch = rp.anchor_channel(p)
    X = rp.mds_map_rss(p, ch)
    ml = rp.rss_ml(p, X, ch)
    crlb = rp.crlb_rss(truth, anchors, tx, rx, oracle["n"], oracle["sigma"], oracle["rho"])["crlb_rmse"]
    print(
        f"Utah44, 4 corner anchors {np.flatnonzero(anchors).tolist()}: oracle channel n={oracle['n']:.3f} "
        f"sigma={oracle['sigma']:.3f} rho={oracle['rho']:.3f} p0={oracle['p0']:.2f}; anchor channel "
        f"({ch['method']}) n={ch['n']:.2f}; MDS-MAP RMSE {_rmse(X, truth, anchors):.3f} m; ML RMSE "
        f"{_rmse(ml['positions'], truth, anchors):.3f} m (n={ml['n']:.2f}); CRLB RMSE {crlb:.3f} m"
    )
    assert ml["success"] and _rmse(ml["positions"], truth, anchors) < _rmse(X, truth, anchors)
