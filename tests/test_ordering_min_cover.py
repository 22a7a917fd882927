"""``ordering.min_cover`` (ours): the smallest cover found within a time limit; checked against a brute-force
minimum cover on tiny instances, against ``exact_cover`` on Fig. 4.4-sized ones, and on a time limit too short
to prove anything (it still returns a valid cover no larger than the pruned greedy's)."""

import itertools

import numpy as np
import pytest

from sensorcal_jax.topology.ordering.cover import (
    candidate_lists,
    covers_all,
    exact_cover,
    greedy_cover,
    min_cover,
    prune_cover,
)


def _brute_min_size(lists) -> int:
    """The minimum cover's size by enumerating subsets of the edge ids in use (tiny instances only)."""
    used = np.unique(lists.edges[lists.edges >= 0])
    for k in range(1, used.size + 1):
        for sub in itertools.combinations(used.tolist(), k):
            if covers_all(lists, sub):
                return k
    return 0


@pytest.mark.parametrize("seed", range(6))
def test_min_cover_is_the_brute_force_minimum_on_tiny_sequences(seed):
    rng = np.random.default_rng(seed)
    V = 4
    seq = rng.integers(0, V, size=int(rng.integers(8, 14)))
    lists = candidate_lists(seq, 2, V)
    ids, info = min_cover(lists, time_limit=5.0)
    assert covers_all(lists, ids) and info["optimal"]
    assert ids.size == info["size"] == _brute_min_size(lists)
    assert info["size"] <= info["greedy_size"]


def _traffic(n_edges, n_obs, seed):
    from sensorcal_jax.sim.planar_graphs import random_planar_graph
    from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic

    rng = np.random.default_rng(seed)
    pos, und = random_planar_graph(10, n_edges=n_edges, rng=rng, area=100.0)
    return simulate_traffic(graph_from_undirected(pos, und), 4, n_obs, rng=rng)


@pytest.mark.parametrize("n_edges", [12, 20])
def test_min_cover_equals_the_exact_cover_size_on_fig_4_4_graphs(n_edges):
    tr = _traffic(n_edges, 3000, seed=n_edges)
    lists = candidate_lists(np.asarray(tr.sensor), 4, 10)
    ids, info = min_cover(lists, time_limit=60.0)  # exact_cover's limit: both must prove the optimum
    exact = exact_cover(lists)
    pruned = prune_cover(lists, greedy_cover(lists)[0])
    assert info["optimal"] and covers_all(lists, ids)
    assert ids.size == exact.size <= pruned.size == info["greedy_size"]
    assert np.all(np.diff(ids) > 0)  # sorted, distinct


def test_a_time_limit_too_short_to_prove_keeps_a_valid_cover():
    # windows longer than the agents need (N = 8 on a 4-agent walk): a large program, 1 ms to solve it
    tr = _traffic(20, 3000, seed=3)
    lists = candidate_lists(np.asarray(tr.sensor), 8, 10)
    ids, info = min_cover(lists, time_limit=1e-3)
    assert covers_all(lists, ids) and ids.size == info["size"] <= info["greedy_size"]
    if info["optimal"]:  # HiGHS may still prove it at once on a fast machine: then it is the minimum
        assert ids.size == exact_cover(lists).size
    else:
        with pytest.raises(RuntimeError, match="did not prove an optimum"):
            exact_cover(lists, time_limit=1e-3)


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), float("inf"), "10"])
def test_min_cover_refuses_a_bad_time_limit(bad):
    lists = candidate_lists(np.array([0, 1, 2, 0, 1, 2]), 1, 3)
    with pytest.raises(ValueError, match="time_limit must be a positive number of seconds"):
        min_cover(lists, time_limit=bad)


def test_order_topology_reports_the_cover_it_found():
    from sensorcal_jax.topology.ordering.infer import order_topology

    tr = _traffic(12, 4000, seed=1)
    r = order_topology(tr, 4, method="min_cover")
    g = order_topology(tr, 4, method="greedy_prune")
    info = r.summary()["cover"]
    assert info["optimal"] and info["size"] == r.n_edges <= g.n_edges == info["greedy_size"]
    assert r.record()["cover"]["size"] == r.n_edges
    with pytest.raises(ValueError, match="time_limit must be a positive"):
        order_topology(tr, 4, method="min_cover", cover_time_limit=0)
