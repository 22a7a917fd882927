"""The global initialization for large range networks (localization.range.initial_map): MDS-MAP pieces on exact
distances, the anchoring, and the MAP refinement on a small simulated network."""

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from sensorcal_jax.io.ranges import validate_range_data
from sensorcal_jax.localization.range import initial_map as ri
from sensorcal_jax.localization.range import metrics
from sensorcal_jax.models.range import MeasurementModel, observation_weights
from sensorcal_jax.sim.range_network import simulate_range_network


def _residual_after_similarity(X, Y):
    s, R, t = ri.similarity_align(X, Y)
    return np.max(np.abs(s * X @ R.T + t - Y))


def test_similarity_align_recovers_a_transform_with_reflection():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(7, 2))
    th = 0.7
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]) @ np.diag([1.0, -1.0])
    Y = 2.5 * X @ R.T + np.array([3.0, -1.0])
    s, R2, t = ri.similarity_align(X, Y)
    assert s == pytest.approx(2.5) and np.allclose(R2, R) and np.allclose(t, [3.0, -1.0])


def test_classical_and_landmark_mds_recover_exact_distances():
    rng = np.random.default_rng(1)
    P = rng.uniform(0, 10, (40, 2))
    D = np.linalg.norm(P[:, None] - P[None], axis=-1)
    assert _residual_after_similarity(ri.classical_mds(D), P) < 1e-9
    land = np.array([0, 5, 9, 17, 23, 31])
    assert _residual_after_similarity(ri.landmark_mds(D[land], land), P) < 1e-9


def test_reading_graph_edges_and_weights():
    r = np.full((4, 4), np.nan)
    r[0, 1], r[1, 0] = 2.0, 4.0  # both directions: their mean
    r[2, 3] = 5.0  # one direction
    r[1, 2] = 0.0  # a zero reading is still an edge
    g = ri.reading_graph(r).toarray()
    assert g[0, 1] == g[1, 0] == 3.0 and g[2, 3] == g[3, 2] == 5.0 and g[1, 2] > 0
    assert np.count_nonzero(g) == 6
    assert np.isfinite(dijkstra(ri.reading_graph(r))).all()


@pytest.fixture(scope="module")
def small_problem():
    d = simulate_range_network(
        seed=3, n_sensors=80, n_beacons=4, area=100.0, sensing_range=35.0, beacon_spread=(15, 35)
    )
    return validate_range_data(d)


def test_initialize_small_network_reaches_the_crlb(small_problem):
    """80 sensors, range 35 in a 100 x 100 area: MDS-MAP lands in the right basin and the MAP refinement's
    RMSE is within 1.5x the CRLB (the MAP of one data set, so not a calibration test: about 1x on such
    networks), better than the MDS start, and the log density rose."""
    p = small_problem
    r = ri.initialize(p)
    free = np.setdiff1d(np.arange(p.n_nodes), p.anchors)
    rmse = lambda X: float(np.sqrt(np.mean(np.sum((X[free] - p.positions[free]) ** 2, axis=1))))
    cr = metrics.crlb(
        p.positions, p.anchors, observation_weights(p.ranges, p.directional), MeasurementModel("gaussian_sqrt")
    )
    assert r.anchored and r.landmarks == 0
    np.testing.assert_allclose(r.refined[p.anchors], p.anchor_positions)
    assert rmse(r.refined) < 1.5 * cr["rmse"], (rmse(r.refined), cr["rmse"])
    assert rmse(r.refined) < rmse(r.mds)
    assert r.map_grad_norm < 1.0
    # landmark MDS on the same network lands close to the full MDS
    X, anchored, used = ri.mds_map(p, landmark_above=10, n_landmarks=20)
    assert used == 20 and anchored and rmse(X) < 2 * rmse(r.mds) + 1.0


def test_disconnected_reading_graph_is_named():
    d = simulate_range_network(seed=0, n_sensors=6, n_beacons=4, area=100.0, sensing_range=200.0)
    r = d["ranges"].copy()
    r[9, :] = np.nan
    r[:, 9] = np.nan
    d["ranges"] = r
    with pytest.raises(ValueError, match=r"connected components: nodes \[9\]"):
        ri.mds_map(validate_range_data(d))


def test_pslp_start_map_runs_only_the_final_stage(small_problem):
    """settings.start = "map": every particle starts at the MAP point and only the final all-data stage runs; the
    posterior mean stays within 1.5x the CRLB on the 80-sensor network."""
    from sensorcal_jax.localization.range.pslp import PSLPSettings, localize

    p = small_problem
    st = PSLPSettings(
        algorithm="standard",
        start="map",
        n_particles=4,
        final_sweeps=20,
        n_draws=5,
        thin=2,
        tune_windows=2,
        tune_window_sweeps=5,
    )
    post = localize(p, settings=st, seed=0, progress=False)
    free = np.setdiff1d(np.arange(p.n_nodes), p.anchors)
    n_free = free.size
    assert post.n_proposals == (2 * 5 + 20 + 5 * 2) * n_free
    cr = metrics.crlb(
        p.positions, p.anchors, observation_weights(p.ranges, p.directional), MeasurementModel("gaussian_sqrt")
    )
    rmse = float(np.sqrt(np.mean(np.sum((post.mean[free] - p.positions[free]) ** 2, axis=1))))
    assert rmse < 1.5 * cr["rmse"], (rmse, cr["rmse"])


def test_start_setting_is_checked():
    from sensorcal_jax.localization.range.pslp import PSLPSettings

    with pytest.raises(ValueError, match="start must be"):
        PSLPSettings(start="mds")
    with pytest.raises(ValueError, match="start 'map' needs anchors"):
        PSLPSettings(start="map", frame=(0, 1, 2))
