"""Batched Level One (``infer_topology_batch``: one N, several ln SSL as one vectorised run) and
``level_two(batch=True)``, against the unbatched runs they must reproduce.

One 7-node planar graph, 3 agents, 1500 observations, K = 10, seed 1, the default 2 chains, for every
test, so the two JIT compilations (batched and unbatched, ~10-20 s each on 2 cores) are shared by the
tests.  With tol = 0.01, patience = 2, max_iter = 15 the four ln SSL values stop at different iterations
(on this data: -9 converges at iteration 12, -7 at 10, -5 runs to max_iter, -3 converges at 3).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sensorcal_jax.sim.planar_graphs import random_planar_graph
from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic
from sensorcal_jax.topology.em import infer_topology, infer_topology_batch
from sensorcal_jax.topology.level2 import level_two

VALUES = [-9.0, -7.0, -5.0, -3.0]
KW = dict(K=10, seed=1, max_iter=15)
# ln SSL = -3 lies above the initial delay density everywhere: every transition goes through the
# source/sink, theta does not depend on the ownership at all, and the log likelihood is the same for
# every ownership up to float32 rounding (1 ulp ~ 5e-4 at -7365).  The burn-in rule compares chain
# log likelihoods, so there a one-ulp reassociation difference of the vectorised sum changes the
# burn-in length, and the chain parts from the unbatched one (theta stays identical).
FLAT = -3.0
GRID_N = [1, 3]  # the Level-Two grid's N values (test_level_two_batch_matches_the_loop)


@pytest.fixture(scope="module")
def runs():
    rng = np.random.default_rng(0)
    pos, und = random_planar_graph(7, edge_ratio=2.0, rng=rng)
    g = graph_from_undirected(pos * 100.0, und)
    tr = simulate_traffic(g, 3, 1500, rng=rng)
    batch = infer_topology_batch(tr, 3, VALUES, **KW)
    single = [infer_topology(tr, 3, v, **KW) for v in VALUES]
    return tr, batch, single


def _assert_theta_close(a, b):
    # theta is float32 inside JAX.  The batch changes only the summation order of reductions (sums
    # of <= 1e4 float32 terms: relative error ~1e-6); as long as every Metropolis decision is the same,
    # that error does not compound, so 1e-5 relative leaves a margin of ~10x.  (On CPU it is 0.)
    np.testing.assert_allclose(a.theta.A, b.theta.A, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(a.theta.mu, b.theta.mu, rtol=1e-5)
    np.testing.assert_allclose(a.theta.sd, b.theta.sd, rtol=1e-5)
    assert float(a.theta.ln_ssl) == float(b.theta.ln_ssl)


def test_batch_reproduces_unbatched_runs_cell_by_cell(runs):
    """Same seed, same randomness: every cell equals its unbatched run.  Asserted: the same number of
    iterations and converged flag, theta allclose (rtol 1e-5), the same burn-in lengths per iteration,
    the changes allclose, and >= 99% of the final samples' entries equal (a single Metropolis decision
    flipped by reassociation could change a few; on CPU all are equal).  The flat-likelihood cell
    (see ``FLAT``) keeps everything but the samples and burn-in lengths."""
    tr, batch, single = runs
    assert len(batch) == len(VALUES)
    for v, rb, ru in zip(VALUES, batch, single):
        assert rb.ln_ssl == v == ru.ln_ssl
        assert (rb.n_iterations, rb.converged) == (ru.n_iterations, ru.converged), v
        _assert_theta_close(rb, ru)
        np.testing.assert_allclose(
            [h["change"] for h in rb.history], [h["change"] for h in ru.history], rtol=1e-4, atol=1e-6
        )
        assert rb.samples.shape == ru.samples.shape == (KW["K"], len(tr.times), 2)  # 2 chains by default
        assert rb.settings == dict(ru.settings, batch_size=len(VALUES))
        assert set(rb.history[0]) == set(ru.history[0])
        if v == FLAT:
            assert np.all(rb.r_data == 0.0) and ru.r_data == 0.0
            continue
        assert [h["n_burnin"] for h in rb.history] == [h["n_burnin"] for h in ru.history], v
        assert np.mean(rb.samples == ru.samples) >= 0.99, v
        np.testing.assert_allclose(rb.edge_rhat, ru.edge_rhat, rtol=1e-4, equal_nan=True)
        for hb, hu in zip(rb.history, ru.history):
            np.testing.assert_allclose(hb["A"], hu["A"], rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(hb["sample_loglik"], hu["sample_loglik"], rtol=1e-5)
            assert hb["proposals"] == hu["proposals"] and hb["r_data"] == pytest.approx(hu["r_data"], abs=1e-6)
    # the results share the batch's wall time equally
    assert len({r.wall_time_s for r in batch}) == 1 and batch[0].wall_time_s > 0


def test_a_cell_that_converges_early_stays_frozen(runs):
    """ln SSL = -9 converges (iteration 12) while -5 runs on to max_iter = 15: the early cell's history
    stops at its own n_iterations, and its theta and samples are those of its unbatched run at that
    iteration -- the three further batch iterations changed nothing in it."""
    _, batch, single = runs
    by = dict(zip(VALUES, zip(batch, single)))
    early, late = by[-9.0], by[-5.0]
    assert early[0].converged and not late[0].converged
    assert early[0].n_iterations < late[0].n_iterations == KW["max_iter"]
    for rb, ru in (early, late, by[FLAT]):
        assert len(rb.history) == rb.n_iterations == ru.n_iterations
        assert [h["iteration"] for h in rb.history] == list(range(1, rb.n_iterations + 1))
        np.testing.assert_array_equal(rb.history[-1]["A"], rb.theta.A)  # theta = its last recorded update
        _assert_theta_close(rb, ru)
    # the stopping rule, per cell: the last `patience` (2) changes below tol, not the one before
    ch = [h["change"] for h in early[0].history]
    assert ch[-1] < 0.01 and ch[-2] < 0.01 and ch[-3] >= 0.01
    assert np.mean(early[0].samples == early[1].samples) >= 0.99
    assert by[FLAT][0].n_iterations == 3 and by[FLAT][0].converged


def test_level_two_batch_matches_the_loop(runs):
    """``level_two(batch=True)`` and ``batch=False`` on N in {1, 3} x the four ln SSL values (max_iter 4: the
    flat cell still stops on its own at iteration 3, before the others): the same best cell, Q_simp (and its
    terms) allclose, the same iteration counts.  N = 3 is the fixture's N, so both grids reuse the two
    programs the fixture compiled (batched and unbatched); N = 1 (no sampling: one agent owns everything)
    is a second row at the cost of a small compilation."""
    tr = runs[0]
    kw = dict(K=KW["K"], seed=KW["seed"], max_iter=4)
    lb = level_two(tr, GRID_N, VALUES, batch=True, **kw)
    ll = level_two(tr, GRID_N, VALUES, batch=False, **kw)
    assert lb.best_index == ll.best_index
    assert lb.settings["batch"] and not ll.settings["batch"]
    for name in ("q_simp", "a_simp", "r_data", "r_adj"):
        np.testing.assert_allclose(getattr(lb, name), getattr(ll, name), rtol=1e-4, atol=1e-8, err_msg=name)
    for i in range(2):
        for j in range(len(VALUES)):
            assert lb.summaries[i][j]["n_iterations"] == ll.summaries[i][j]["n_iterations"]
            assert lb.results[i][j].n_agents == GRID_N[i] and lb.results[i][j].ln_ssl == VALUES[j]
    assert lb.summaries[1][VALUES.index(FLAT)]["n_iterations"] == 3 < kw["max_iter"]  # N = 3: as in the fixture
    for j, v in enumerate(VALUES):  # the N = 3 row sampled: its cells are the fixture's runs cut at max_iter
        assert lb.results[1][j].samples.shape == (KW["K"], len(tr.times), 2)
        if v != FLAT:
            assert lb.summaries[1][j]["n_iterations"] == min(kw["max_iter"], runs[2][j].n_iterations)


def test_batch_input_validation():
    ev = ([0.0, 1.0, 2.0, 3.0], [0, 1, 0, 1])
    with pytest.raises(ValueError, match="ln_ssl_values must be non-empty"):
        infer_topology_batch(ev, 2, [])
    with pytest.raises(ValueError, match="ln_ssl_values must be a non-empty sequence"):
        infer_topology_batch(ev, 2, -5.0)
    for bad in (math.nan, math.inf, "a", True):
        with pytest.raises(ValueError, match="ln_ssl_values: every value must be a real number or -inf"):
            infer_topology_batch(ev, 2, [-5.0, bad])
    with pytest.raises(ValueError, match="ln_ssl_values has duplicate values"):
        infer_topology_batch(ev, 2, [-5.0, -4.0, -5.0])
    with pytest.raises(ValueError, match="ln_ssl_values has duplicate values"):
        infer_topology_batch(ev, 2, [-math.inf, -math.inf])
    # the other arguments are validated as in infer_topology
    with pytest.raises(ValueError, match="n_agents must be"):
        infer_topology_batch(ev, 0, [-5.0])
    with pytest.raises(ValueError, match="K must"):
        infer_topology_batch(ev, 2, [-5.0], K=0)
    with pytest.raises(ValueError, match="4 events but n_agents = 5"):
        infer_topology_batch(ev, 5, [-5.0])
    with pytest.raises(ValueError, match="init_owner"):
        infer_topology_batch(ev, 2, [-5.0], init_owner=[0, 1])
    with pytest.raises(ValueError, match="batch must be True or False"):
        level_two(ev, [2], [-5.0], batch="yes")
