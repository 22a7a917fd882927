"""The weighted least-squares baseline (``localization.least_squares_localize``)."""

from __future__ import annotations

import numpy as np
import pytest

from sensorcal_jax.io.ranges import validate_range_data
from sensorcal_jax.localization import least_squares_localize
from sensorcal_jax.localization.range.baselines import _Residuals
from sensorcal_jax.localization.range.metrics import crlb
from sensorcal_jax.models.range import KINDS, MeasurementModel, observation_weights
from sensorcal_jax.sim import simulate_range_network

MODELS = {
    "gaussian_sqrt": MeasurementModel("gaussian_sqrt", c=1.7),
    "gaussian_const": MeasurementModel("gaussian_const", sigma=0.8),
    "gaussian_prop": MeasurementModel("gaussian_prop", k=0.15),
    "lognormal": MeasurementModel("lognormal", sigma_log=0.3),
}


def _network(seed=0, n_sensors=6, area=20.0):
    """4 beacons + n_sensors, every directed pair measured (readings left to the caller)."""
    sim = simulate_range_network(
        seed, n_sensors=n_sensors, n_beacons=4, area=area, sensing_range=None, directional=True
    )
    pos = sim["positions"]
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    np.fill_diagonal(d, np.nan)
    return sim, d


def _crlb_rmse(problem, model):
    w = observation_weights(problem.ranges, problem.directional)
    return crlb(problem.positions, problem.anchors, w, model)["rmse"]


@pytest.mark.parametrize("kind", KINDS)
def test_noise_free_network_is_recovered(kind):
    sim, d = _network(1)
    prob = validate_range_data({**sim, "ranges": d})
    fit = least_squares_localize(prob, MODELS[kind], init="beacons")
    # the 1e-6 smoothing of d^2 biases the fit by O(1e-6 / d) ~ 1e-7; 1e-5 is far below any real error
    np.testing.assert_allclose(fit.positions, sim["positions"], atol=1e-5, rtol=0)
    assert fit.rmse() < 1e-5 and fit.cost < 1e-10
    assert fit.rmse(fit.starts[0]) < 1e-3  # trilateration from exact beacon readings is itself exact
    np.testing.assert_array_equal(fit.positions[prob.anchors], prob.anchor_positions)  # beacons stay pinned
    if kind == "gaussian_prop":
        return  # relative-error weights: residuals stay bounded far away, and 4 random starts all end in local minima
    multi = least_squares_localize(prob, MODELS[kind], n_starts=4, seed=0)
    np.testing.assert_allclose(multi.positions, sim["positions"], atol=1e-5, rtol=0)
    assert multi.n_starts_reaching_best >= 1


@pytest.mark.slow
def test_noisy_rmse_is_close_to_the_crlb():
    """Small noise (sd = 0.1 sqrt(d)): WLS is nearly efficient, so its RMSE over replicate readings is ~ CRLB.

    100 replicates of the readings on one fixed 10-node network.  Monte Carlo sd of the RMSE ratio
    (delta method on the mean squared error, from the replicates) about 0.035; 300 replicates put the
    ratio at 1.00 +- 0.02, so the asserted band [0.85, 1.2] is over 4 sd wide on either side.
    """
    model = MeasurementModel("gaussian_sqrt", c=0.01)
    sim, d = _network(2)
    rng = np.random.default_rng(5)
    sq = []
    for _ in range(100):
        r = model.sample(rng, np.nan_to_num(d))
        np.fill_diagonal(r, np.nan)
        fit = least_squares_localize({**sim, "ranges": r}, model, init="beacons")
        sq.append(fit.rmse() ** 2)
    bound = _crlb_rmse(validate_range_data(sim), model)
    sq = np.asarray(sq)
    ratio = np.sqrt(sq.mean()) / bound
    mc_sd = 0.5 * sq.std(ddof=1) / np.sqrt(sq.size) / sq.mean() * ratio
    assert mc_sd < 0.06, f"Monte Carlo error {mc_sd:.3f} too large for the band"
    assert 0.85 < ratio < 1.2, f"RMSE / CRLB = {ratio:.3f} (MC sd {mc_sd:.3f})"


def test_uniform_starts_are_seeded_and_summarised():
    sim = simulate_range_network(3, n_sensors=5, n_beacons=4, area=20.0)
    a = least_squares_localize(sim, n_starts=3, seed=7)
    b = least_squares_localize(sim, n_starts=3, seed=7)
    c = least_squares_localize(sim, n_starts=3, seed=8)
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not np.array_equal(a.starts, c.starts)
    assert a.starts.shape == a.positions_per_start.shape == (3, 9, 2)
    area = np.asarray(sim["area"])
    assert np.all((a.starts[:, 4:] >= area[0]) & (a.starts[:, 4:] <= area[1]))
    assert a.cost == a.cost_per_start.min()
    s = a.summary()
    assert s["n_starts"] == 3 and s["rmse"] == a.rmse() and len(s["rmse_per_start"]) == 3
    explicit = least_squares_localize(sim, init=a.starts)  # the same starts given as an array
    np.testing.assert_allclose(explicit.cost_per_start, a.cost_per_start, rtol=1e-12)


@pytest.mark.parametrize("kind", KINDS)
def test_analytic_jacobian_matches_finite_differences(kind):
    sim = simulate_range_network(4, n_sensors=5, n_beacons=3, area=20.0, measurement=MODELS[kind])
    prob = validate_range_data(sim)
    r = prob.ranges if kind != "lognormal" else np.where(prob.ranges == 0, np.nan, prob.ranges)
    free = np.arange(3, prob.n_nodes)
    res = _Residuals(MODELS[kind], r, True, np.asarray(prob.positions, float), free)
    z = prob.positions[free].reshape(-1) + np.random.default_rng(0).normal(0, 1.0, 2 * free.size)
    h = 1e-6
    num = np.stack([(res(z + h * e) - res(z - h * e)) / (2 * h) for e in np.eye(z.size)], axis=1)
    np.testing.assert_allclose(res.jacobian(z), num, rtol=1e-5, atol=1e-7)


def test_bad_inputs_name_the_field():
    sim = simulate_range_network(0, n_sensors=4, n_beacons=3, area=20.0)
    with pytest.raises(ValueError, match="problem"):
        least_squares_localize([1, 2, 3])
    with pytest.raises(ValueError, match="anchors"):
        least_squares_localize({**sim, "anchors": [], "anchor_positions": np.zeros((0, 2))})
    no_beacons = validate_range_data(
        {**sim, "anchors": [], "anchor_positions": np.zeros((0, 2))}, allow_no_anchors=True
    )
    with pytest.raises(ValueError, match="anchors"):
        least_squares_localize(no_beacons)
    with pytest.raises(ValueError, match="model"):
        least_squares_localize(sim, "gaussian_sqrt")
    zero = np.array(sim["ranges"], float)
    zero[4, 5] = 0.0
    with pytest.raises(ValueError, match="ranges"):
        least_squares_localize({**sim, "ranges": zero}, MeasurementModel("lognormal"))
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="n_starts"):
            least_squares_localize(sim, n_starts=bad)
    with pytest.raises(ValueError, match="seed"):
        least_squares_localize(sim, seed="0")
    with pytest.raises(ValueError, match="init"):
        least_squares_localize(sim, init="random")
    with pytest.raises(ValueError, match="init"):
        least_squares_localize(sim, init=np.zeros((2, 3, 2)))
    with pytest.raises(ValueError, match="init"):
        least_squares_localize(sim, init=np.full((1, 7, 2), np.nan))
