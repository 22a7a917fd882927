"""Patch rotate / reflect moves (localization/range/proposals.py): the patch table, the exact block delta,
the symmetric proposal, and invariance of the posterior.

The statistical test runs C independent chains side by side; final states of independent chains
are iid, so a two-sample difference of means has sd sqrt(2 var / C) (stated in the test); it
asserts |z| < 4.5.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import networkx as nx
import numpy as np
import pytest

from sensorcal_jax.io.ranges import validate_range_data
from sensorcal_jax.localization.range.proposals import (
    _patch_transform,
    patch_delta,
    patch_sweep,
    patch_table,
    ring_proposal,
)
from sensorcal_jax.localization.range.pslp import PSLPSettings, prepare_problem
from sensorcal_jax.mcmc.single_site import SingleSiteState, build_sweep
from sensorcal_jax.models.range import (
    MeasurementModel,
    build_range_data,
    data_terms,
    local_delta,
    logdensity,
    numpy_logdensity,
)
from sensorcal_jax.sim import simulate_range_network

MODEL = MeasurementModel("gaussian_sqrt")


@functools.cache
def _net(seed, n_sensors=30, sensing_range=35.0):
    sim = simulate_range_network(seed, n_sensors=n_sensors, n_beacons=4, sensing_range=sensing_range)
    prob = validate_range_data(sim)
    return prob, prepare_problem(prob, PSLPSettings(allow_unconnected=True))


def test_patch_table_is_the_free_bfs_ball():
    prob, pp = _net(0)
    nbr = np.asarray(pp.data.nbr)
    g = nx.Graph()
    g.add_nodes_from(range(prob.n_nodes))
    for i in range(prob.n_nodes):
        g.add_edges_from((i, int(j)) for j in nbr[i] if j != i)
    free = [i for i in range(prob.n_nodes) if not pp.fixed[i]]
    for r in (1, 2):
        t = patch_table(nbr, pp.fixed, r)
        for c in range(prob.n_nodes):
            row = t[c][t[c] < prob.n_nodes].tolist()
            if pp.fixed[c]:
                assert row == []
                continue
            ball = set(nx.ego_graph(g.subgraph(free), c, radius=r).nodes())
            assert row[0] == c and set(row) == ball and len(row) == len(ball)
    assert patch_table(nbr, pp.fixed, 1, max_size=3).shape[1] == 3
    with pytest.raises(ValueError, match="radius"):
        patch_table(nbr, pp.fixed, 0)


@pytest.mark.parametrize("neg", [False, True])
def test_patch_delta_equals_the_dense_numpy_density_change(neg):
    """Rotated / reflected patches (and a random non-rigid block change) against the dense NumPy
    oracle's log density difference, with censored readings, an active mask and (neg=True)
    negative information."""
    prob, pp = _net(1, n_sensors=16, sensing_range=45.0)
    n = prob.n_nodes
    ranges = prob.ranges.copy()
    i0, j0 = 10, int(np.flatnonzero(np.isfinite(ranges[10]))[1])
    ranges[i0, j0] = 0.0  # a censored reading
    lo = np.where(pp.fixed[:, None], pp.lower, 0.0)
    hi = np.where(pp.fixed[:, None], pp.upper, 100.0)
    data = build_range_data(
        ranges, pp.fixed, lo, hi, directional=True, max_range=35.0, negative_information=neg, neg_width=2.0
    )
    terms = data_terms(data)
    assert terms == (True, neg)
    rng = np.random.default_rng(0)
    active = (rng.uniform(size=n) < 0.6).astype(np.float32)
    active[pp.fixed] = 1.0
    X = pp.truth + np.where(pp.fixed[:, None], 0.0, rng.normal(0, 2.0, (n, 2)))
    X = np.clip(X, lo, hi)
    table = patch_table(np.asarray(data.nbr), pp.fixed, 1, max_size=6)  # (negative information: every pair
    checked = 0  # is a neighbour, the whole network one patch; a truncated ball keeps it local)
    for c in np.flatnonzero(~pp.fixed)[:3]:
        idx = table[c][table[c] < n]
        for kind in (0, 1, 2):
            b = int(np.asarray(data.nbr)[c][0])
            Xi = X[idx][..., None]
            if kind < 2:
                Y = np.asarray(
                    _patch_transform(
                        kind,
                        jnp.asarray(Xi),
                        jnp.asarray(X[c][:, None]),
                        jnp.asarray(X[b][:, None]),
                        jnp.asarray([0.2]),
                    )
                )[..., 0]
            else:
                Y = X[idx] + rng.normal(0, 1.0, (len(idx), 2))
            Xn = X.copy()
            Xn[idx] = Y
            kw = dict(
                directional=True,
                lower=lo,
                upper=hi,
                active=active,
                max_range=35.0,
                negative_information=neg,
                neg_width=2.0,
            )
            want = numpy_logdensity(MODEL, Xn, ranges, **kw) - numpy_logdensity(MODEL, X, ranges, **kw)
            got = float(
                patch_delta(
                    MODEL,
                    data,
                    jnp.asarray(X[..., None], jnp.float32),
                    jnp.asarray(idx),
                    jnp.asarray(Y[..., None], jnp.float32),
                    jnp.asarray(active),
                    terms,
                )[0]
            )
            if np.isfinite(want):
                assert abs(got - want) < 2e-3 * max(1.0, abs(want)), (c, kind, got, want)
                checked += 1
            else:
                assert got == -np.inf
    assert checked >= 5


def test_patch_proposal_is_an_involution_given_its_draws():
    """Rotation by theta then -theta, and reflection twice, return every patch node (pivot fixed)."""
    rng = np.random.default_rng(2)
    X = jnp.asarray(rng.uniform(0, 100, (7, 2, 3)), jnp.float32)
    xc, xb, th = X[0], X[3], jnp.asarray(rng.uniform(-math.pi, math.pi, 3), jnp.float32)
    Y = _patch_transform(0, X, xc, xb, th)
    np.testing.assert_allclose(np.asarray(_patch_transform(0, Y, Y[0], Y[3], -th)), np.asarray(X), atol=1e-4)
    np.testing.assert_array_equal(np.asarray(Y[0]), np.asarray(X[0]))  # the pivot
    Z = _patch_transform(1, X, xc, xb, th)
    np.testing.assert_allclose(np.asarray(Z)[[0, 3]], np.asarray(X)[[0, 3]], atol=1e-4)  # on the line
    np.testing.assert_allclose(np.asarray(_patch_transform(1, Z, Z[0], Z[3], th)), np.asarray(X), atol=1e-4)
    # rigid: every pairwise distance kept
    d = lambda A: np.linalg.norm(np.asarray(A)[:, None] - np.asarray(A)[None], axis=2)
    np.testing.assert_allclose(d(Y), d(X), atol=1e-3)
    np.testing.assert_allclose(d(Z), d(X), atol=1e-3)


def test_patch_sweep_running_density_and_counts():
    prob, pp = _net(3)
    data = pp.data
    terms = data_terms(data)
    C = 6
    free = np.flatnonzero(~pp.fixed)
    table = jnp.asarray(patch_table(np.asarray(data.nbr), pp.fixed, 1))
    x0 = np.repeat(pp.truth[:, :, None], C, 2)
    x0[free] += np.random.default_rng(0).normal(0, 0.3, (len(free), 2, C))
    x0 = jnp.asarray(np.clip(x0, np.asarray(data.lower)[..., None], np.asarray(data.upper)[..., None]), jnp.float32)
    st = SingleSiteState(x0, logdensity(MODEL, data, x0, None, terms))
    sweep = jax.jit(patch_sweep(MODEL, data, table, jnp.asarray(free, jnp.int32), 40, None, terms))
    acc = 0
    for k in jax.random.split(jax.random.key(0), 5):
        st, info = sweep(k, st)
        a, p = info.accepted, info.proposed
        acc += float(a.sum())
        assert float(p.sum()) == 40 * C and float(np.asarray(p)[:, pp.fixed].sum()) == 0
    np.testing.assert_allclose(
        np.asarray(st.logdensity), np.asarray(logdensity(MODEL, data, st.position, None, terms)), rtol=1e-5, atol=1e-2
    )
    assert acc > 0  # small-angle / near-identity patch moves do get accepted
    assert np.all(np.asarray(st.position)[pp.fixed] == np.asarray(x0)[pp.fixed])


@pytest.mark.slow
def test_patch_moves_leave_the_posterior_invariant():
    """8 sensors, 4 beacons, range 40: chains of (single-site ring sweep + patch sweep) against
    chains of the single-site sweep alone (itself checked against grid quadrature in test_pslp),
    from the same start, equal sweeps: two-sample z of every coordinate's mean and of its
    second moment about the truth, C = 2000 chains each (sd sqrt(2 var / C))."""
    prob, pp = _net(5, n_sensors=8, sensing_range=40.0)
    data = pp.data
    terms = data_terms(data)
    free = np.flatnonzero(~pp.fixed)
    C = 2000
    table = jnp.asarray(patch_table(np.asarray(data.nbr), pp.fixed, 1))
    prop = ring_proposal(data, None, 0.1, 0.1, 0.1, MODEL)
    site = build_sweep(lambda x, i, new: local_delta(MODEL, data, x, i, new, None, terms), "random", proposal=prop)
    patch = patch_sweep(MODEL, data, table, jnp.asarray(free, jnp.int32), len(free), None, terms)
    x0 = np.repeat(pp.truth[:, :, None], C, 2)
    x0 = jnp.asarray(x0, jnp.float32)
    st0 = SingleSiteState(x0, logdensity(MODEL, data, x0, None, terms))
    sc = jnp.full((prob.n_nodes, 1), 2.0, jnp.float32)
    sites = jnp.asarray(free, jnp.int32)

    @functools.partial(jax.jit, static_argnums=(2,))
    def run(key, st, with_patch):
        def body(s, k):
            k1, k2 = jax.random.split(k)
            s = site(k1, s, sc, sites, data.coord_mask)[0]
            if with_patch:
                s, ap = patch(k2, s)
                return s, ap.accepted.sum()
            return s, 0.0

        return jax.lax.scan(body, st, jax.random.split(key, 300))

    a, acc_a = run(jax.random.key(1), st0, True)
    b, _ = run(jax.random.key(2), st0, False)
    assert float(acc_a.sum()) > 100  # patch moves were accepted
    xa = np.asarray(a.position)[free].reshape(-1, C).T.astype(float)
    xb = np.asarray(b.position)[free].reshape(-1, C).T.astype(float)
    var = 0.5 * (xa.var(0) + xb.var(0))
    z = (xa.mean(0) - xb.mean(0)) / np.sqrt(2 * var / C)
    assert np.all(np.abs(z) < 4.5), z
    t = pp.truth[free].reshape(-1)
    qa, qb = (xa - t) ** 2, (xb - t) ** 2
    z2 = (qa.mean(0) - qb.mean(0)) / np.sqrt((qa.var(0) + qb.var(0)) / C)
    assert np.all(np.abs(z2) < 4.5), z2
