"""Ch.4 ordering-only topology: kernels against plain-Python references, greedy against the exact oracle."""

from collections import Counter

import numpy as np
import pytest

from sensorcal_jax.sim.planar_graphs import random_planar_graph
from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic
from sensorcal_jax.topology.ordering.cover import (
    candidate_lists,
    covers_all,
    edges_to_adjacency,
    exact_cover,
    greedy_cover,
    prune_cover,
    tally,
    threshold_mu,
)
from sensorcal_jax.topology.ordering.infer import order_topology
from sensorcal_jax.topology.ordering.reference import (
    reference_exact,
    reference_greedy,
    reference_lists,
    reference_tally,
)
from sensorcal_jax.topology.ordering.result import true_adjacency


def _expand(L):
    """Counter {frozenset of edge ids: windows} of a CandidateLists."""
    c = Counter()
    for row, w in zip(L.edges, L.weight):
        c[frozenset(int(e) for e in row if e >= 0)] += int(w)
    return c


def _random_case(rng):
    V = int(rng.integers(2, 7))
    N = int(rng.integers(1, 5))
    n = int(rng.integers(N + 1, 40))
    return rng.integers(0, V, size=n), N, V, bool(rng.integers(2))


def test_lists_and_tally_match_reference():
    rng = np.random.default_rng(1)
    for _ in range(200):
        seq, N, V, loops = _random_case(rng)
        L = candidate_lists(seq, N, V, self_loops=loops)
        ref = reference_lists(seq, N, V, loops)
        assert _expand(L) == Counter(ref)
        assert L.n_windows == len(seq) - N and L.n_empty == L.n_windows - len(ref)
        assert tally(L).tolist() == reference_tally(ref, V)


def test_lists_general_key_path():
    """V ** W above 2 ** 62: the windows are merged by rows, not by an integer key."""
    rng = np.random.default_rng(2)
    V, N = 3000, 5
    seq = rng.integers(0, 4, size=300) * 700  # few distinct sensors, large indices
    L = candidate_lists(seq, N, V)
    assert _expand(L) == Counter(reference_lists(seq, N, V))


def test_greedy_matches_reference_and_exact_oracle():
    rng = np.random.default_rng(3)
    for _ in range(150):
        seq, N, V, loops = _random_case(rng)
        L = candidate_lists(seq, N, V, self_loops=loops)
        ref = reference_lists(seq, N, V, loops)
        order, gains = greedy_cover(L)
        assert order.tolist() == reference_greedy(ref)
        assert int(gains.sum()) == len(ref)  # every window explained exactly once
        if not ref:
            assert order.size == 0
            continue
        assert covers_all(L, order)
        ex = exact_cover(L)
        assert covers_all(L, ex)
        opt = len(ex)
        if len(set().union(*ref)) <= 14:
            assert opt == reference_exact(ref)
        # never better than the optimum, and within the greedy's H(d) bound, d = the most windows one edge
        # explains (edges are the sets of the set cover, windows its elements)
        d = int(tally(L).max())
        assert opt <= len(order) <= opt * sum(1.0 / k for k in range(1, d + 1)) + 1e-9
        pr = prune_cover(L, order)
        assert covers_all(L, pr) and set(pr.tolist()) <= set(order.tolist()) and opt <= len(pr)


def test_greedy_strictly_worse_than_exact_somewhere():
    """The oracle is not vacuous: on random instances the greedy sometimes takes more edges than the optimum."""
    rng = np.random.default_rng(4)
    worse = 0
    for _ in range(200):
        seq = rng.integers(0, 6, size=30)
        L = candidate_lists(seq, 3, 6)
        worse += len(greedy_cover(L)[0]) > len(exact_cover(L))
    assert worse > 0


def _sim(n_nodes, n_edges, n_agents, n_obs, seed):
    rng = np.random.default_rng(seed)
    pos, und = random_planar_graph(n_nodes, n_edges=n_edges, rng=rng, area=100.0)
    g = graph_from_undirected(pos, und)
    return g, simulate_traffic(g, n_agents, n_obs, rng=rng)


def test_lemma3_true_graph_covers_every_window():
    """Lemma 3: with the true N (and any larger one) the true edges meet every candidate list."""
    for seed in range(3):
        g, tr = _sim(8, 10, 3, 3000, seed)
        truth = np.flatnonzero(true_adjacency(g, 8).ravel())
        for N in (3, 4, 6):
            L = candidate_lists(tr.sensor, N, 8)
            assert L.n_empty == 0 and covers_all(L, truth)
        # with too few agents assumed some list escapes the true graph (a non-edge must be added)
        assert not covers_all(candidate_lists(tr.sensor, 1, 8), truth)


def test_lemma2_exact_recovers_truth_with_many_observations():
    g, tr = _sim(8, 9, 2, 6000, 11)
    L = candidate_lists(tr.sensor, 2, 8)
    assert np.array_equal(edges_to_adjacency(exact_cover(L), 8), true_adjacency(g, 8))


def test_threshold_formula():
    assert threshold_mu(1005, 5, 10, "printed") == pytest.approx(1000 * 4 * 5 / 90)
    assert threshold_mu(1005, 5, 10) == pytest.approx(1000 * (5 * 4 / 2) / 90)  # K Q / |E|
    with pytest.raises(ValueError, match="mu_reading"):
        threshold_mu(10, 2, 3, "other")


def test_bad_inputs_name_the_problem():
    with pytest.raises(ValueError, match="longer than the sequence"):
        candidate_lists([0, 1, 0], 3, 2)
    with pytest.raises(ValueError, match="n_agents"):
        candidate_lists([0, 1, 0], 0, 2)
    with pytest.raises(ValueError, match=">= 0"):
        candidate_lists([0, -1, 0], 1)
    with pytest.raises(ValueError, match="outside"):
        candidate_lists([0, 5, 0], 1, 3)
    with pytest.raises(ValueError, match="at least 2"):
        order_topology([0, 0, 0], 1)
    with pytest.raises(ValueError, match="method"):
        order_topology([0, 1, 0], 1, method="magic")


def test_self_loops_option():
    """One agent on 0 -> {0, 1}, 1 -> 2, 2 -> 0 (it dwells at 0): only with self_loops is the loop found."""
    rng = np.random.default_rng(0)
    nxt = {0: (0, 1), 1: (2,), 2: (0,)}
    seq = [0]
    for _ in range(500):
        seq.append(int(rng.choice(nxt[seq[-1]])))
    truth = np.zeros((3, 3), bool)
    truth[[0, 0, 1, 2], [0, 1, 2, 0]] = True
    with_loops = order_topology(np.array(seq), 1, self_loops=True, method="exact")
    assert with_loops.hamming(truth) == 0
    assert order_topology(np.array(seq), 1, self_loops=True).hamming(truth) == 0  # the greedy too
    without = order_topology(np.array(seq), 1, method="exact")
    assert not without.adjacency.diagonal().any() and without.hamming(truth) == 1


def test_search_rule():
    """The chosen N is the first whose graph is no more than tol edges larger than the graph of N + 1."""
    g, tr = _sim(8, 10, 2, 3000, 7)
    full = order_topology(tr, None, full_curve=True, n_max=6)
    sizes = {c["n_agents"]: c["n_edges"] for c in full.curve}
    assert sorted(sizes) == [1, 2, 3, 4, 5, 6]
    for tol in (0, 2, 5):
        r = order_topology(tr, None, tol=tol, n_max=6)
        drops = [sizes[N] - sizes[N + 1] for N in range(1, 6)]
        first = next((N for N, d in zip(range(1, 6), drops) if d <= tol), None)
        if first is None:
            assert r.n_agents == 6 and r.search_stopped is False
        else:
            assert r.n_agents == first and r.search_stopped
            assert [c["n_agents"] for c in r.curve] == list(range(1, first + 2))
            assert r.n_edges == sizes[first]


def test_knee_rule_takes_the_end_of_the_largest_drop():
    g, tr = _sim(8, 10, 2, 3000, 7)
    r = order_topology(tr, None, rule="knee", n_max=6)
    sizes = [c["n_edges"] for c in r.curve]
    assert [c["n_agents"] for c in r.curve] == list(range(1, 7))
    drops = [a - b for a, b in zip(sizes, sizes[1:])]
    assert r.n_agents == int(np.argmax(drops)) + 2 and r.n_edges == sizes[r.n_agents - 1]
    assert r.n_agents == 2 and r.hamming(g) <= 2  # two agents, 3000 detections
    with pytest.raises(ValueError, match="rule"):
        order_topology(tr, None, rule="elbow")


def test_search_on_simulated_traffic_curve_shape():
    """Theorem 3 with finite data: the graph shrinks (weakly) as the assumed N grows, for the exact cover."""
    g, tr = _sim(8, 10, 2, 3000, 5)
    r = order_topology(tr, None, method="exact", full_curve=True, n_max=4)
    sizes = [c["n_edges"] for c in r.curve]
    assert all(a >= b for a, b in zip(sizes, sizes[1:]))


def test_result_graph_record_and_initial_A():
    g, tr = _sim(8, 10, 2, 2000, 6)
    r = order_topology(tr, 2)
    G = r.graph
    assert set(G.nodes) == set(r.labels) and G.number_of_edges() == r.n_edges
    for u, v, d in G.edges(data=True):
        assert d["tally"] == r.tally[int(u), int(v)]
    rec = r.record(g)
    assert rec["hamming"] == r.hamming(g) == rec["missed_edges"] + rec["extra_edges"]
    assert len(rec["edges"]) == r.n_edges and set(rec["tally"]) == {f"{a}->{b}" for a, b in rec["edges"]}
    A = r.initial_A()
    assert A.shape == (9, 9) and np.allclose(A.sum(1), 1.0) and A[8, 8] == 0
    i = np.argwhere(r.adjacency)[0][0]
    out = r.adjacency[i]
    assert A[i, :8][out].min() > A[i, :8][~out].max()  # each inferred out-edge outweighs every other sensor
    s = r.summary()
    assert s["n_edges"] == r.n_edges and s["n_curve"] == [(2, r.n_edges)]
