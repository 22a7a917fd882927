"""Warm start of the Ch.3 MCEM from the Ch.4 ordering-only estimate (thesis Ch.8 §2)."""

import numpy as np
import pytest

from sensorcal_jax.models.ownership import initial_params
from sensorcal_jax.sim.planar_graphs import random_planar_graph
from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic
from sensorcal_jax.topology import MCEMSettings, infer_topology, level_two, order_topology

S = MCEMSettings(K=8, max_iter=8, n_chains=2)
# every run of this module has S's shapes (K, chains, the world's events), so the MCEM iteration compiles once
# per N; the short runs only stop earlier
S1 = MCEMSettings(K=S.K, max_iter=1, n_chains=S.n_chains)


@pytest.fixture(scope="module")
def world():
    rng = np.random.default_rng(3)
    pos, und = random_planar_graph(6, n_edges=8, rng=rng, area=100.0)
    g = graph_from_undirected(pos, und)
    return g, simulate_traffic(g, 2, 1200, rng=rng)


def test_explicit_uniform_start_is_the_default(world):
    g, tr = world
    base = infer_topology(tr, 2, -10.0, S, seed=0)
    m = g.n_nodes
    A0 = np.asarray(initial_params(m, 1.0, 1.0, -10.0).A)
    same = infer_topology(tr, 2, -10.0, S, seed=0, init_A=A0)
    assert base.settings["init_A"] == "uniform" and same.settings["init_A"] == "matrix"
    assert same.n_iterations == base.n_iterations
    assert np.array_equal(np.asarray(same.theta.A), np.asarray(base.theta.A))


def test_ordering_start_is_used_and_no_worse(world):
    g, tr = world
    base = infer_topology(tr, 2, -10.0, S, seed=0)
    warm = infer_topology(tr, 2, -10.0, S, seed=0, init_A="ordering")
    assert warm.settings["init_A"] == "ordering"
    # the first iteration's sample log likelihood starts higher from the ordering estimate
    assert warm.history[0]["mean_sample_loglik"] > base.history[0]["mean_sample_loglik"]
    assert warm.metrics(g)["hamming_edges"] <= base.metrics(g)["hamming_edges"]
    # the same through an OrderingResult
    r = order_topology(tr, 2)
    again = infer_topology(tr, 2, -10.0, S, seed=0, init_A=r)
    assert np.array_equal(np.asarray(again.theta.A), np.asarray(warm.theta.A))


def test_ordering_delays_start(world):
    g, tr = world
    res = infer_topology(tr, 2, -10.0, S, seed=0, init_A="ordering", init_mu="ordering")
    assert res.settings["init_A"] == "ordering" and res.settings["init_delays"] == "ordering"
    assert res.metrics(g)["hamming_edges"] == 0


def test_sensor_block_and_delays(world):
    g, tr = world
    m = g.n_nodes
    block = np.full((m, m), 0.8 / m)
    mu = np.full((m, m), 30.0)
    res = infer_topology(tr, 2, -10.0, S1, seed=0, init_A=block, init_mu=mu, init_sd=np.sqrt(mu))
    assert res.settings["init_delays"] and res.n_iterations == 1


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"init_A": "magic"}, "init_A must be None, 'ordering'"),
        ({"init_A": np.ones((3, 3))}, "init_A must have shape"),
        ({"init_A": np.full((7, 7), 0.5)}, "rows summing to 1"),
        ({"init_mu": np.ones((2, 2))}, "init_mu must be a"),
        ({"init_sd": -np.ones((6, 6))}, "init_sd must be a"),
        ({"init_mu": "ordering"}, "needs init_A='ordering'"),
        ({"init_A": "ordering", "init_mu": "guess"}, "init_mu must be None, 'ordering'"),
    ],
)
def test_bad_warm_starts(world, kw, match):
    g, tr = world
    with pytest.raises(ValueError, match=match):
        infer_topology(tr, 2, -10.0, S1, seed=0, **kw)


def test_ordering_result_of_other_sensors_refused(world):
    g, tr = world
    other = order_topology(np.tile(np.arange(6), 20), 1, labels=[f"x{i}" for i in range(6)])
    with pytest.raises(ValueError, match="are not the events'"):
        infer_topology(tr, 2, -10.0, S1, seed=0, init_A=other)


def test_level_two_passes_the_warm_start(world):
    g, tr = world
    l2 = level_two(tr, [2, 3], [-10.0], MCEMSettings(K=S.K, max_iter=2), seed=0, init_A="ordering")
    assert all(r.settings["init_A"] == "ordering" for row in l2.results for r in row)


def test_ordering_delays_match_reference_and_truth(world):
    from sensorcal_jax.topology.ordering.delays import ordering_delays, ordering_delays_reference

    g, tr = world
    r = order_topology(tr, 2)
    rng = np.random.default_rng(0)
    for n in (40, 300):
        t, s = tr.times[:n], tr.sensor[:n]
        adj = r.adjacency | (rng.random(r.adjacency.shape) < 0.2)
        got = ordering_delays(t, s, adj, 2, min_count=1)
        ref = ordering_delays_reference(list(t), [int(x) for x in s], adj.tolist(), 2, min_count=1)
        for x, y in zip(got, ref):
            assert np.allclose(x, y, equal_nan=True)
    mu, sd, cnt = ordering_delays(tr.times, tr.sensor, r.adjacency, 2)
    D = g.delay_matrix()
    ok = np.isfinite(mu) & np.isfinite(D)
    assert ok.sum() >= 0.8 * np.isfinite(D).sum()
    # the medians sit near the true mean transit times (sd = sqrt(mean) per transition)
    assert np.median(np.abs(mu[ok] - D[ok]) / D[ok]) < 0.2
