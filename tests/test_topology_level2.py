"""Level Two (thesis Ch.3 §3): the simplicity quotient Q_simp and the grid search over (N, ln SSL)."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from sensorcal_jax.models.ownership import OwnershipParams
from sensorcal_jax.sim.planar_graphs import random_planar_graph
from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic
from sensorcal_jax.topology import TopologyResult
from sensorcal_jax.topology.level2 import (
    Q_SIMP_DEFAULTS,
    a_simp,
    explained_ratio,
    level_two,
    q_simp,
    q_simp_terms,
    r_adj,
)


def _result(A, r_data, samples):
    A = np.asarray(A, float)
    m = A.shape[0] - 1
    theta = OwnershipParams(A, np.ones((m, m)), np.ones((m, m)), np.float64(-5.0))
    samples = np.asarray(samples)
    n = samples.shape[1]
    return TopologyResult(
        theta=theta,
        labels=tuple(str(i) for i in range(m)),
        n_agents=2,
        family="truncnorm",
        K=samples.shape[0],
        n_chains=samples.shape[2],
        history=[{"r_data": r_data}],
        converged=True,
        wall_time_s=0.0,
        samples=samples,
        times=np.arange(n, dtype=float),
        sensor=np.zeros(n, np.int32),
    )


def test_table_3_2_defaults():
    assert Q_SIMP_DEFAULTS == dict(beta=2.0, gamma=0.9, tau=0.2, kappa=2.0, lam=1.0)


def test_a_simp_by_hand():
    A = [[0.5, 0.5], [1.0, 0.0]]
    assert a_simp(A) == pytest.approx(0.25 + 0.25 + 1.0)
    assert a_simp(A, beta=3) == pytest.approx(0.125 + 0.125 + 1.0)
    # a uniform belief is the least simple row-stochastic matrix; a deterministic one the most
    assert a_simp(np.full((4, 4), 0.25)) == pytest.approx(1.0)
    assert a_simp(np.eye(4)) == pytest.approx(4.0)
    with pytest.raises(ValueError, match="square"):
        a_simp(np.ones(3))
    with pytest.raises(ValueError, match=">= 0"):
        a_simp([[-0.1, 1.1], [0.5, 0.5]])
    with pytest.raises(ValueError, match="beta"):
        a_simp(A, beta=0)


def test_r_adj_by_hand():
    assert r_adj(0.9) == 1.0  # gamma is the optimum
    assert r_adj(0.5) == pytest.approx(math.exp(-0.16 / 0.2))
    assert r_adj(1.0) == pytest.approx(math.exp(-0.01 / 0.2))
    assert r_adj(0.0, gamma=0.9, tau=0.1) == pytest.approx(math.exp(-8.1))  # Fig. 3.6's tau
    assert math.isnan(r_adj(float("nan")))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        r_adj(1.5)
    with pytest.raises(ValueError, match="tau"):
        r_adj(0.5, tau=0.0)


def test_q_simp_each_term_on_a_hand_built_result():
    # M = 2 sensors + source/sink; A_simp over the 2 x 2 sensor block (default) or all 9 entries
    A = [[0.0, 0.8, 0.2], [0.6, 0.0, 0.4], [0.5, 0.5, 0.0]]
    a_full = 0.64 + 0.04 + 0.36 + 0.16 + 0.25 + 0.25
    a_sens = 0.64 + 0.36
    # K = 2 samples, n = 5, C = 1: sample 0 uses agents {0, 1} (3 inner transitions), sample 1 agent {0} (4)
    samples = np.array([[0, 0, 1, 1, 1], [0, 0, 0, 0, 0]])[:, :, None]
    res = _result(A, 0.8, samples)
    r_obs = 0.8 * 7 / 10  # direct transitions / observations, pooled over the 2 samples
    assert explained_ratio(res) == pytest.approx(r_obs)
    assert explained_ratio(res, per="transition") == pytest.approx(0.8)
    t = q_simp_terms(res)
    assert t["a_simp"] == pytest.approx(a_sens) and t["r_data"] == pytest.approx(r_obs)
    assert t["r_adj"] == pytest.approx(math.exp(-((r_obs - 0.9) ** 2) / 0.2))
    assert t["q_simp"] == pytest.approx(a_sens**2 * math.exp(-((r_obs - 0.9) ** 2) / 0.2))
    assert q_simp(res) == t["q_simp"]
    # the options: the full A, Level One's r_data, other shaping values, an explicit r_data
    assert q_simp(res, sensors_only=False, per="transition") == pytest.approx(
        a_full**2 * math.exp(-((0.8 - 0.9) ** 2) / 0.2)
    )
    assert q_simp(res, beta=1, kappa=1, lam=2, gamma=0.5, tau=1.0) == pytest.approx(
        1.4 * math.exp(-((r_obs - 0.5) ** 2)) ** 2
    )  # beta = 1: the block sums to 0.8 + 0.6
    assert q_simp(res, sensors_only=False, beta=1, kappa=1, lam=2, gamma=0.5, tau=1.0) == pytest.approx(
        3.0 * math.exp(-((r_obs - 0.5) ** 2)) ** 2
    )
    assert q_simp(res, r_data=0.9) == pytest.approx(a_sens**2)
    with pytest.raises(ValueError, match="per must be"):
        explained_ratio(res, per="edge")


def test_level_two_grid_search_on_a_small_simulation(capsys):
    """8-node planar graph (32 directed edges), 3 agents, 1500 observations; N in {2, 3, 5}, ln SSL in {-8, -4}.
    Level One is cut to K = 10, max_iter = 6 (a sweep costs ~ stride x observations, and the stride grows with
    N: the N = 5 row is most of the run; the grid's machinery does not need more data).
    Which N wins is reported, not asserted: on 5 such graphs with 3000 observations at K = 20, max_iter = 30 the
    true N = 3 won 3 times (N = 2 the other 2) with A_simp over the full (M+1) x (M+1) A, 5 times with
    ``sensors_only=True`` (the default)."""
    rng = np.random.default_rng(0)
    pos, und = random_planar_graph(8, edge_ratio=2.0, rng=rng)
    g = graph_from_undirected(pos * 100.0, und)
    tr = simulate_traffic(g, 3, 1500, rng=rng)
    l2 = level_two(tr, [2, 3, 5], [-8, -4], K=10, seed=0, max_iter=6)
    assert l2.q_simp.shape == l2.a_simp.shape == l2.r_data.shape == l2.r_adj.shape == (3, 2) == l2.shape
    assert np.all(np.isfinite(l2.q_simp))
    bi, bj = l2.best_index
    assert l2.q_simp[bi, bj] == l2.q_simp.max()
    assert l2.best is l2.results[bi][bj]
    assert (l2.best.n_agents, l2.best.ln_ssl) == (l2.best_n_agents, l2.best_ln_ssl)
    for i, N in enumerate([2, 3, 5]):
        for j, lv in enumerate([-8.0, -4.0]):
            s = l2.summaries[i][j]
            r = l2.results[i][j]
            assert (s["n_agents"], s["ln_ssl"]) == (N, lv) == (r.n_agents, r.ln_ssl)
            assert s["q_simp"] == l2.q_simp[i, j] == pytest.approx(q_simp(r))
            assert s["q_simp"] == pytest.approx(s["a_simp"] ** 2 * s["r_adj"])
    # ln SSL = -4 is above the initial delay density almost everywhere: nearly all data go through the
    # source/sink, R_data ~ 0, and R_adj punishes it
    assert np.all(l2.r_data[:, 1] < 0.1) and np.all(l2.r_adj[:, 1] < 0.05)
    assert bj == 0
    fig = l2.plot()
    assert len(fig.axes) == 2  # the heat map and its colour bar
    s = l2.summary()
    assert s["best_n_agents"] == l2.best_n_agents and len(s["q_simp"]) == 3
    hams = [[l2.results[i][j].metrics(g)["hamming_per_edge"] for j in range(2)] for i in range(3)]
    with capsys.disabled():  # reported, not asserted: whether Q_simp picked the true N = 3
        print(
            f"\n[level two] true N = 3, selected N = {l2.best_n_agents}, ln SSL = {l2.best_ln_ssl:g}; "
            f"Q_simp = {np.round(l2.q_simp, 3).tolist()}; A_simp = {np.round(l2.a_simp, 3).tolist()}; "
            f"R_data = {np.round(l2.r_data, 4).tolist()}; Hamming/edge = {hams}"
        )


def test_level_two_input_validation():
    ev = ([0.0, 1.0, 2.0, 3.0], [0, 1, 0, 1])
    with pytest.raises(ValueError, match="non-empty"):
        level_two(ev, [], [-5.0])
    with pytest.raises(ValueError, match="integer >= 1"):
        level_two(ev, [0, 2], [-5.0])
    with pytest.raises(ValueError, match="integer >= 1"):
        level_two(ev, [2.5], [-5.0])
    with pytest.raises(ValueError, match="duplicate"):
        level_two(ev, [2, 2], [-5.0])
    with pytest.raises(ValueError, match="real number or -inf"):
        level_two(ev, [2], [float("nan")])
    with pytest.raises(ValueError, match="non-empty sequence"):
        level_two(ev, 3, [-5.0])
    with pytest.raises(ValueError, match="tau"):
        level_two(ev, [2], [-5.0], tau=0)
    with pytest.raises(ValueError, match="per must be"):
        level_two(ev, [2], [-5.0], per="edge")


def test_edge_delays_and_delay_plot_on_a_hand_built_result(tmp_path):
    """edge_delays: consecutive observations of each agent, minus the ones explained by the source/sink."""
    A = [[0.0, 0.9, 0.1], [0.9, 0.0, 0.1], [0.5, 0.5, 0.0]]
    theta = OwnershipParams(np.asarray(A), np.full((2, 2), 10.0), np.full((2, 2), 1.0), np.float64(-8.0))
    times = np.array([0.0, 1.0, 10.0, 11.5, 20.0, 60.0])
    sensor = np.array([0, 1, 1, 0, 0, 1], np.int32)
    owner = np.array([0, 1, 0, 1, 0, 0])  # agent 0: 0 -> 10 -> 20 -> 60 (s 0, 1, 0, 1); agent 1: 1 -> 11.5 (1, 0)
    res = TopologyResult(
        theta=theta,
        labels=("a", "b"),
        n_agents=2,
        family="truncnorm",
        K=1,
        n_chains=1,
        history=[],
        converged=True,
        wall_time_s=0.0,
        samples=owner[None, :, None],
        times=times,
        sensor=sensor,
    )
    d = res.edge_delays()
    # agent 0: a->b 10 (direct), b->a 10 (direct), a->b 40 (density ~ e^-450 < SSL: through the source/sink)
    # agent 1: b->a 10.5 (direct)
    assert set(d) == {(0, 1), (1, 0)}
    np.testing.assert_allclose(d[(0, 1)], [10.0])
    np.testing.assert_allclose(np.sort(d[(1, 0)]), [10.0, 10.5])
    fig = res.plot_delays(path=tmp_path / "delays.png")
    assert (tmp_path / "delays.png").stat().st_size > 1000
    assert len([ax for ax in fig.axes if ax.has_data()]) == 2  # the two edges above the threshold
