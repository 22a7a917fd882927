"""Baselines: Ellis et al. delay histograms (thesis Ch.2 §1.4), the Martin-Pryer-Zanetti anonymous-chain estimator."""

from __future__ import annotations

import numpy as np
import pytest

from sensorcal_jax.sim.planar_graphs import random_planar_graph
from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic
from sensorcal_jax.topology.baselines import delay_histograms, ellis_topology, mpz_transition_matrix
from sensorcal_jax.topology.metrics import hamming_error_per_edge


def _traffic(seed, n_agents, n_obs=3000):
    rng = np.random.default_rng(seed)
    pos, und = random_planar_graph(8, edge_ratio=2.0, rng=rng)
    g = graph_from_undirected(pos * 100.0, und)
    return g, simulate_traffic(g, n_agents, n_obs, rng=rng)


def test_delay_histograms_by_hand():
    # pairs within 2.5: (0 -> 1, d = 1) and (1 -> 0, d = 2); (0 -> 0, d = 3) is outside the window
    H, edges = delay_histograms([0.0, 1.0, 3.0], [0, 1, 0], 2, window=2.5, bin_width=1.0)
    assert H.shape == (2, 2, 3) and H.sum() == 2
    assert H[0, 1, 1] == 1 and H[1, 0, 2] == 1
    np.testing.assert_allclose(edges, [0.0, 1.0, 2.0, 2.5])
    # a delay exactly equal to the window lands in the last bin
    H, _ = delay_histograms([0.0, 2.0], [0, 1], 2, window=2.0, bin_width=1.0)
    assert H[0, 1, 1] == 1 and H.sum() == 1


def test_ellis_threshold_rule_by_hand():
    """Two sensors; 0 -> 1 always 5 s later, 1 -> 0 after 40 s: with window 10 only the 0 -> 1 histogram is
    non-empty: one bin of 20 counts over 10 bins, mean 2, std 6, threshold 2 + weight * 6."""
    t, s = [], []
    for k in range(20):
        t += [45.0 * k, 45.0 * k + 5.0]
        s += [0, 1]
    res = ellis_topology((t, s), window=10.0, bin_width=1.0, weight=2.0)
    h = res.histograms[0, 1].astype(float)
    assert h[5] == 20 and h.sum() == 20
    assert res.threshold[0, 1] == pytest.approx(h.mean() + 2.0 * h.std())  # 2 + 2 * 6 = 14
    assert res.links.tolist() == [[False, True], [False, False]]
    np.testing.assert_allclose(res.A, [[0.0, 1.0], [0.0, 0.0]])
    assert res.mu[0, 1] == pytest.approx(5.5)  # centre of bin [5, 6)
    assert res.peak_excess[0, 1] == pytest.approx(18.0)
    # a single-bin peak c over B bins exceeds mean + weight * std iff weight < sqrt(B - 1) = 3
    assert not ellis_topology((t, s), window=10.0, bin_width=1.0, weight=3.5).links.any()


def test_ellis_recovers_single_agent_traffic_well():
    """1 agent, 3000 observations, random 8-node planar graphs (32 directed edges), the default parameters:
    mean Hamming error per edge over 4 graphs 0.09 at our defaults (the method's known weakness is multi-hop
    peaks); we assert <= 0.2 on average and <= 0.35 per graph."""
    errs = []
    for seed in range(4):
        g, tr = _traffic(seed, 1)
        res = ellis_topology(tr)
        m = res.metrics(g)
        errs.append(m["hamming_per_edge"])
        assert res.A.shape == (8, 8)
        np.testing.assert_allclose(res.A.sum(1)[res.links.any(1)], 1.0)
        assert not np.diag(res.links).any()
        assert hamming_error_per_edge(g.transition_matrix(), res.A) == m["hamming_per_edge"]
    assert max(errs) <= 0.35 and np.mean(errs) <= 0.2, errs


def test_mpz_single_agent_is_the_empirical_transition_matrix():
    for seed in (0, 1):
        g, tr = _traffic(seed, 1)
        res = mpz_transition_matrix(tr, 1)
        s = tr.sensor
        C = np.zeros((8, 8))
        np.add.at(C, (s[:-1], s[1:]), 1)
        np.testing.assert_allclose(res.A, C / C.sum(1, keepdims=True))
        m = res.metrics(g)
        assert m["hamming_per_edge"] == 0.0 and m["err_a"] < 0.1, m  # ~375 visits per node


def _merged_chains(P, k, n, rng):
    """k independent chains (started from the stationary law), merged by a uniformly random interleaving:
    at each step a uniformly chosen walker moves and its new state is recorded."""
    m = P.shape[0]
    w, v = np.linalg.eig(P.T)
    pi = np.real(v[:, np.argmin(np.abs(w - 1))])
    pi /= pi.sum()
    who = rng.integers(0, k, size=n)
    seq = np.empty(n, np.int64)
    cum = np.cumsum(P, 1)
    for a in range(k):
        idx = np.flatnonzero(who == a)
        x = rng.choice(m, p=pi)
        u = rng.random(idx.size)
        out = np.empty(idx.size, np.int64)
        for t in range(idx.size):
            x = min(int(np.searchsorted(cum[x], u[t], side="right")), m - 1)
            out[t] = x
        seq[idx] = out
    return seq, pi


def test_mpz_recovers_P_on_its_generative_model():
    rng = np.random.default_rng(3)
    P = np.array(
        [
            [0.0, 0.6, 0.4, 0.0, 0.0],
            [0.3, 0.0, 0.0, 0.7, 0.0],
            [0.0, 0.2, 0.0, 0.3, 0.5],
            [0.5, 0.0, 0.0, 0.0, 0.5],
            [0.0, 0.0, 0.9, 0.1, 0.0],
        ]
    )
    k, n = 3, 120_000
    seq, pi = _merged_chains(P, k, n, rng)
    res = mpz_transition_matrix(seq, k, clip=False)
    # rows of the unclipped estimate sum to exactly 1: k * 1 - (k - 1) * 1
    np.testing.assert_allclose(res.raw.sum(1), 1.0, atol=1e-12)
    # tolerance from the sample size: k * N(u, v) / N(u) has binomial standard error k sqrt(q (1 - q) / N(u));
    # (k - 1) Pi(v) has ~ (k - 1) sqrt(Pi (1 - Pi) / (n / k)) x a mixing allowance of 3; 5 sigma for each
    q = res.pair_counts / res.first_counts[:, None]
    se = k * np.sqrt(q * (1 - q) / res.first_counts[:, None]) + 3 * (k - 1) * np.sqrt(pi * (1 - pi) / (n / k))
    err = np.abs(res.raw - P)
    assert np.all(err <= 5 * se + 1e-12), (err.max(), (err / se).max())
    assert err.max() < 0.05
    clipped = mpz_transition_matrix(seq, k)
    np.testing.assert_allclose(clipped.A.sum(1), 1.0)
    assert np.all(clipped.A >= 0)
    assert np.abs(clipped.A - P).max() < 0.06
    np.testing.assert_array_equal(clipped.A > 0.1, P > 0.1)
    # the estimator without the factor k would not even give stochastic rows
    naive = res.pair_counts / res.first_counts[:, None] - (k - 1) * res.pi[None, :]
    assert np.allclose(naive.sum(1), 2 - k)


def test_mpz_on_multi_agent_traffic_runs():
    """The simulator interleaves walkers by timing, not uniformly at random: only a smoke check there."""
    g, tr = _traffic(0, 3)
    res = mpz_transition_matrix(tr, 3)
    assert res.A.shape == (8, 8) and np.all(res.A >= 0)
    rows = res.A.sum(1)
    assert np.all((np.abs(rows - 1) < 1e-12) | (rows == 0))
    assert np.isfinite(res.metrics(g)["hamming_per_edge"])


def test_baseline_input_validation():
    ok = ([0.0, 1.0, 2.0], [0, 1, 0])
    with pytest.raises(ValueError, match="k must be an integer"):
        mpz_transition_matrix(ok, 0)
    with pytest.raises(ValueError, match="k must be an integer"):
        mpz_transition_matrix(ok, 1.5)
    with pytest.raises(ValueError, match="at least 2 observations"):
        mpz_transition_matrix(np.array([0]), 1)
    with pytest.raises(ValueError, match="must be >= 0"):
        mpz_transition_matrix(np.array([0, -1, 1]), 1)
    with pytest.raises(ValueError, match="window"):
        ellis_topology(ok, window=0.0)
    with pytest.raises(ValueError, match="window"):
        ellis_topology(ok, window=float("nan"))
    with pytest.raises(ValueError, match="must not exceed window"):
        ellis_topology(ok, window=1.0, bin_width=2.0)
    with pytest.raises(ValueError, match="weight"):
        ellis_topology(ok, weight=-1.0)
    with pytest.raises(ValueError, match="distinct sensor"):
        ellis_topology(([0.0, 1.0], [0, 0]))
    with pytest.raises(ValueError, match="same time"):
        ellis_topology(([1.0, 1.0], [0, 1]))
    with pytest.raises(ValueError, match="vertices"):
        g, tr = _traffic(0, 1, 200)
        ellis_topology(([0.0, 1.0, 2.0], [0, 1, 2])).metrics(g)
