"""M-step, EM loop, metrics, result object and input validation (thesis Ch.3 §2.1, §2.3, §4.1)."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")

import jax.numpy as jnp
import numpy as np
import pytest

from sensorcal_jax.models import ownership as ow
from sensorcal_jax.sim.planar_graphs import random_planar_graph
from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic
from sensorcal_jax.topology import (
    SOURCE_SINK,
    delay_error,
    err_a,
    hamming_error_per_edge,
    infer_topology,
)
from sensorcal_jax.topology.mstep import (
    mstep,
    numpy_mstep,
    numpy_transition_stats,
    theta_change,
    transition_stats,
)


@pytest.mark.parametrize("family,a_pc,ss_pc", [("truncnorm", 0.0, 0.0), ("truncnorm", 0.5, 1.0), ("gamma", 0.0, 1.0)])
def test_mstep_matches_numpy_reference(family, a_pc, ss_pc):
    rng = np.random.default_rng(7)
    n, m, n_agents, K = 50, 3, 3, 5
    t = np.sort(rng.uniform(0, 60, n))
    s = rng.integers(0, m, n)
    A = rng.dirichlet(np.ones(m + 1), size=m + 1)
    A[0, 2] = 0.0  # an edge without a delay distribution: its transitions go through SS
    A /= A.sum(1, keepdims=True)
    th = ow.make_params(A, rng.uniform(1, 5, (m, m)), rng.uniform(0.5, 3, (m, m)), -3.0, xp=np)
    dn = ow.make_data(t, s, m, xp=np)
    samples = rng.integers(0, n_agents, (K, n))
    ref = numpy_transition_stats(dn, th, samples, n_agents, family)
    assert 0 < ref["n_outlier"] < ref["n_inner"]  # both branches of the mixture occur
    st = transition_stats(
        ow.make_data(t, s, m), ow.make_params(*th), jnp.asarray(samples.T, jnp.int32), n_agents=n_agents, family=family
    )
    np.testing.assert_array_equal(np.asarray(st.counts), ref["counts"])
    assert int(st.n_inner) == ref["n_inner"] and int(st.n_outlier) == ref["n_outlier"]
    nd = np.zeros((m, m))
    for (i, j), d in ref["delays"].items():
        nd[i, j] = len(d)
    np.testing.assert_array_equal(np.asarray(st.n_direct), nd)
    new = mstep(st, ow.make_params(*th), 0.05, a_pc, ss_pc)
    want = numpy_mstep(ref, th, 0.05, a_pc, ss_pc)
    np.testing.assert_allclose(np.asarray(new.A), want.A, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.asarray(new.mu), want.mu, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(new.sd), want.sd, rtol=1e-4)
    np.testing.assert_allclose(np.asarray(new.A).sum(1), 1.0, rtol=1e-6)
    assert theta_change(th, want) > 0


def test_outlier_transitions_are_excluded_from_delay_fit():
    """One agent: 0->1 delays 2.0, 2.1 and 50.0 (the last below the SSL), 1->0 delays 2.0, 1.9."""
    times = [0.0, 2.0, 4.0, 6.1, 8.0, 58.0]
    sensor = [0, 1, 0, 1, 0, 1]
    A = np.array([[0.1, 0.8, 0.1], [0.8, 0.1, 0.1], [0.5, 0.5, 0.0]])
    th = ow.make_params(A, np.full((2, 2), 2.0), np.full((2, 2), 0.5), -8.0)
    st = transition_stats(ow.make_data(times, sensor, 2), th, jnp.zeros((6, 1), jnp.int32), n_agents=1)
    c = np.asarray(st.counts)
    want = np.array(
        [
            [0, 2, 1],  # 0->1 twice direct; the 50 s one counts as 0 -> SS ...
            [2, 0, 1],  # ... 1->0 twice; the end: 1 -> SS
            [1, 1, 0],
        ]
    )  # start SS -> 0; and SS -> 1, the second half of the outlier
    np.testing.assert_array_equal(c, want)
    new = mstep(st, th, 0.01)
    np.testing.assert_allclose(np.asarray(new.mu)[0, 1], 2.05, rtol=1e-6)  # 50.0 not in the fit
    np.testing.assert_allclose(np.asarray(new.sd)[0, 1], 0.05, rtol=1e-4)  # ML sd of (2.0, 2.1)
    np.testing.assert_allclose(np.asarray(new.mu)[1, 0], 1.95, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(new.A)[0], [0, 2 / 3, 1 / 3], rtol=1e-6)
    # the edges nobody used keep their old delay parameters (they have a = 0)
    assert float(new.mu[0, 0]) == 2.0 and float(new.A[0, 0]) == 0.0
    assert int(st.n_outlier) == 1 and int(st.n_inner) == 5


def test_metrics_by_hand():
    A = np.array([[0, 0.5, 0.5], [1.0, 0, 0], [0.5, 0.5, 0]])  # 5 directed edges
    B = np.array(
        [
            [0, 0.92, 0.05, 0.03],  # edge 0->2 missed (0.05 <= 0.1)
            [0.7, 0.0, 0.3, 0.0],  # spurious 1->2 (0.3 > 0.1)
            [0.5, 0.45, 0.0, 0.05],
            [0.3, 0.3, 0.4, 0.0],
        ]
    )
    assert hamming_error_per_edge(A, B) == pytest.approx(2 / 5)
    assert hamming_error_per_edge(A, B, threshold=0.02) == pytest.approx(1 / 5)  # now only 1->2 differs
    assert err_a(A, B) == pytest.approx(0.42**2 + 0.45**2 + 0.3**2 + 0.3**2 + 0.05**2)
    D = np.full((3, 3), np.nan)
    D[0, 1], D[0, 2], D[1, 0], D[2, 0], D[2, 1] = 10, 20, 10, 20, 30
    mu = np.full((3, 3), 5.0)
    mu[0, 1], mu[1, 0], mu[2, 0], mu[2, 1], mu[0, 2] = 11, 9, 22, 30, 99
    e, missing = delay_error(D, mu, B)
    assert missing == 0 and e == pytest.approx((1 + 1 + 4 + 0 + 79**2) / 5)
    B2 = B.copy()
    B2[0, 2] = 0.0  # no estimate at all on a true edge
    e2, missing2 = delay_error(D, mu, B2)
    assert missing2 == 1 and e2 == pytest.approx((1 + 1 + 4 + 0) / 4)
    with pytest.raises(ValueError, match="A_est must have shape"):
        err_a(A, np.zeros((5, 5)))


# The second random graph is the same check again on another instance (the whole run is ~10 s of sampling
# on 2 cores); the default run keeps graph 0, which exercises the same code path and asserts the same
# properties (exact recovery, Err_A, delay MSE, the result's graph, summary and plot).
@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.slow)])
def test_infer_topology_recovers_small_random_planar_graphs(seed):
    """A small version of the Fig. 3.8 check: random 8-node planar graphs with 4 directed edges per node
    (32 directed edges), 3 agents, 4000 noise-free observations, true N given; two graphs (seeds 0, 1)."""
    rng = np.random.default_rng(seed)
    pos, und = random_planar_graph(8, edge_ratio=2.0, rng=rng)
    g = graph_from_undirected(pos * 100.0, und)
    tr = simulate_traffic(g, 3, 4000, rng=rng)
    res = infer_topology(tr, n_agents=3, ln_ssl=-10.0, K=20, seed=seed, max_iter=30, positions=pos)
    m = res.metrics(g)
    assert m["hamming_per_edge"] == 0.0, m
    # Err_A: 64 sensor pairs, ~100 transitions per edge -> sampling noise alone is ~0.02
    assert m["err_a"] < 0.15 and m["delay_mse"] < 5.0, m  # delay sd ~ sqrt(35) = 6, ~100 per edge x 20 samples
    assert m["delay_missing_edges"] == 0
    s = res.summary()
    assert s["n_edges_inferred"] == 32 and s["n_iterations"] == len(res.history) >= 2
    assert s["converged"] == (res.history[-1]["change"] < 0.01 and res.history[-2]["change"] < 0.01)
    G = res.graph
    assert set(G.nodes) == {str(i) for i in range(8)} | {SOURCE_SINK}
    sensor_edges = [(u, v) for u, v in G.edges if SOURCE_SINK not in (u, v)]
    assert sorted(sensor_edges) == sorted((str(a), str(b)) for a, b in g.edges)
    A_true = g.transition_matrix()
    for u, v, d in G.edges(data=True):  # the graph exposes theta
        if SOURCE_SINK in (u, v):
            assert d["probability"] == pytest.approx(float(res.theta.A[G.nodes[u]["index"], G.nodes[v]["index"]]))
            continue
        i, j = int(u), int(v)
        assert d["probability"] == pytest.approx(A_true[i, j], abs=0.1)
        assert (d["delay_mean"], d["delay_sd"]) == (float(res.theta.mu[i, j]), float(res.theta.sd[i, j]))
    fig = res.plot(true_graph=g)
    assert len(fig.axes) == 2
    # the log likelihood of the samples rises from the first E-step to the last
    assert res.history[-1]["mean_sample_loglik"] > res.history[0]["mean_sample_loglik"]


@pytest.mark.parametrize(
    "text,match",
    [
        ("t,sensor\n1,a\n2,b\n", "missing column"),
        ("time,sensor\n1,a\nxyz,b\n", "not a number"),
        ("time,sensor\n1,a\ninf,b\n", "not finite"),
        ("time,sensor\n1,a\n2,a\n3,a\n", "distinct sensor"),
    ],
)
def test_bad_event_files(tmp_path, text, match):
    p = tmp_path / "ev.csv"
    p.write_text(text)
    with pytest.raises(ValueError, match=match):
        infer_topology(p, n_agents=1, ln_ssl=-5.0)


def test_bad_arguments():
    t, s = [0.0, 1.0, 2.0], [0, 1, 0]
    with pytest.raises(ValueError, match="3 events but n_agents = 4"):
        infer_topology((t, s), n_agents=4, ln_ssl=-5.0)
    with pytest.raises(ValueError, match="only 1 distinct sensor"):
        infer_topology(([0.0, 1.0, 2.0], ["a", "a", "a"]), n_agents=1, ln_ssl=-5.0)
    with pytest.raises(ValueError, match="not finite"):
        infer_topology(([0.0, math.nan, 2.0], s), n_agents=1, ln_ssl=-5.0)
    with pytest.raises(ValueError, match="times must be numbers"):
        infer_topology((["0", "x", "2"], s), n_agents=1, ln_ssl=-5.0)
    for kw, match in [
        ({"n_agents": 0}, "n_agents"),
        ({"ln_ssl": math.nan}, "ln_ssl"),
        ({"ln_ssl": "a"}, "ln_ssl"),
        ({"K": 0}, "K must"),
        ({"family": "weibull"}, "family"),
        ({"tol": -1.0}, "tol"),
        ({"stride": 1}, "stride"),
        ({"init_owner": [0, 1]}, "init_owner"),
    ]:
        args = {"n_agents": 2, "ln_ssl": -5.0, **kw}
        with pytest.raises(ValueError, match=match):
            infer_topology((t, s), **args)
    with pytest.raises(ValueError, match="events must be"):
        infer_topology(42, n_agents=1, ln_ssl=-5.0)
