"""Coloured Metropolis-within-Gibbs (mcmc/coloured.py): proper colourings, an exact NumPy replay, the exact target.

Statistical tests run many independent chains side by side in the trailing axis; their final
states are iid draws, so the Monte Carlo error of a mean is sd / sqrt(C) and of a variance
var * sqrt(2 / (C - 1)) (stated per test); each test asserts |z| < 4.5, which a right kernel
passes ~always, while the typical bug (a class holding two neighbours, a dropped padding update
applied, a wrong running density) moves the moments by tens of sigmas.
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
from sensorcal_jax.localization.range.proposals import ring_proposal
from sensorcal_jax.localization.range.pslp import PSLPSettings, prepare_problem
from sensorcal_jax.localization.range.reference import NumpyRangeKernel
from sensorcal_jax.mcmc.coloured import (
    build_coloured_sweep,
    check_colouring,
    colour_classes,
    coloured,
    coloured_randomness,
    interaction_graph,
    pad_classes,
)
from sensorcal_jax.mcmc.single_site import SingleSiteState, build_sweep, gaussian_site_proposal, init
from sensorcal_jax.models.range import MeasurementModel, data_terms, local_delta, logdensity
from sensorcal_jax.sim import simulate_range_network

# ---------------------------------------------------------------------------
# (b) colourings
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_colouring_is_proper_on_random_graphs(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 200))
    g = nx.gnp_random_graph(n, float(rng.uniform(0.01, 0.3)), seed=seed)
    sites = np.sort(rng.choice(n, size=max(1, n - int(rng.integers(0, 5))), replace=False))
    for strategy in ("largest_first", "smallest_last", "random_sequential"):
        cl = colour_classes(g, sites, strategy=strategy)
        check_colouring(g, cl, n)
        real = cl[cl < n]
        assert sorted(real.tolist()) == sorted(sites.tolist())  # every site exactly once
        assert cl.shape[0] <= max(dict(g.subgraph(sites.tolist()).degree()).values(), default=0) + 1  # greedy bound
    # the same graph as a padded (N, K) neighbour table (padding = the row itself, as RangeData.nbr)
    k = max([d for _, d in g.degree()] + [1])
    table = np.tile(np.arange(n)[:, None], (1, k))
    for i in range(n):
        nb = sorted(g.neighbors(i))
        table[i, : len(nb)] = nb
    assert nx.utils.graphs_equal(interaction_graph(table), g)
    cl = colour_classes(table, sites)
    check_colouring(g, cl, n)


def test_bad_colourings_and_tables_are_named():
    g = nx.path_graph(4)
    with pytest.raises(ValueError, match="neighbours 1 and 2 share colour class 0"):
        check_colouring(g, np.array([[1, 2], [0, 3]]), 4)
    with pytest.raises(ValueError, match="site 1 in classes 0 and 1"):
        check_colouring(g, np.array([[1, 4], [1, 3]]), 4)
    with pytest.raises(ValueError, match="names node 7"):
        interaction_graph(np.array([[1], [7]]))
    with pytest.raises(ValueError, match="distinct"):
        colour_classes(g, [1, 1])
    with pytest.raises(ValueError, match="order must be one of"):
        build_coloured_sweep(lambda x, i, n: 0.0, order="random")
    assert pad_classes(np.array([[0, 2], [1, 4]]), 3, 4, 9).tolist() == [[0, 2, 9, 9], [1, 4, 9, 9], [9, 9, 9, 9]]


# ---------------------------------------------------------------------------
# (a) the coloured sweep == a plain NumPy loop over the sites, fed the same draws
# ---------------------------------------------------------------------------

MODEL = MeasurementModel("gaussian_sqrt")
C = 3


@functools.cache
def _sparse_problem(seed):
    sim = simulate_range_network(seed, n_sensors=40, n_beacons=4, sensing_range=35.0, directional=True)
    prob = validate_range_data(sim)
    pp = prepare_problem(prob, PSLPSettings())
    return prob, pp


def _numpy_coloured_sweep(kernel, X, classes, rnd, c, scales, n_sites):
    """One coloured sweep for chain c: classes in the drawn order, sites of a class one after another."""
    acc = np.zeros(n_sites)
    colour, noise, aux, log_u = (np.asarray(v, np.float64) for v in rnd)
    for k in colour.astype(int):
        for s, i in enumerate(classes[k]):
            if i >= n_sites:
                continue
            a = aux[k, s, :, c] if aux.shape[2] else np.zeros(4)
            new, _, log_h = kernel.propose(X, int(i), noise[k, s, :, c], a, scales[i])
            if log_u[k, s, c] < kernel.local_delta(X, int(i), new) + log_h:
                X[i] = new
                acc[i] += 1
    return X, acc


@pytest.mark.parametrize("ring,order", [(False, "systematic"), (True, "shuffle")])
def test_coloured_sweep_matches_a_numpy_site_by_site_replay(ring, order):
    """Sparse network (range 35 of 100): the JAX class-at-a-time sweep and a sequential NumPy loop
    over the same sites (in the drawn class order), on the same random numbers, end at the same
    states (float32 rounding), with the same acceptances, and the running log density is the
    density of where the chains ended.  A class holding two neighbours would break the replay
    (the NumPy loop reads the neighbour's new position, the vectorised step its old one)."""
    prob, pp = _sparse_problem(3)
    data = pp.data
    n = prob.n_nodes
    free = np.flatnonzero(~pp.fixed)
    classes = colour_classes(np.asarray(data.nbr), free)
    assert 3 <= classes.shape[0] < len(free) // 2  # genuinely parallel, genuinely constrained
    classes = pad_classes(classes, classes.shape[0] + 1, classes.shape[1] + 2, n)  # padding must be inert
    p = 0.1 if ring else 0.0
    prop = ring_proposal(data, None, p, p, p, MODEL) if ring else gaussian_site_proposal
    terms = data_terms(data)
    assert terms[0]  # censored readings (r = 0) present: their terms are in the replay too
    sweep = jax.jit(
        build_coloured_sweep(lambda x, i, new: local_delta(MODEL, data, x, i, new, None, terms), order, proposal=prop)
    )
    rng = np.random.default_rng(0)
    x0 = np.repeat(pp.truth[:, :, None], C, axis=2)
    x0[free] += rng.normal(0, 6.0 if ring else 1.0, (free.size, 2, C))
    x0 = np.clip(x0, np.asarray(data.lower)[..., None], np.asarray(data.upper)[..., None]).astype(np.float32)
    scales = rng.uniform(0.5, 3.0, n).astype(np.float32)
    kernel = NumpyRangeKernel(
        MODEL,
        prob.ranges,
        np.asarray(data.lower),
        np.asarray(data.upper),
        directional=True,
        p_rotate=p,
        p_reflect=p,
        p_trilat=p,
        coord_mask=np.asarray(data.coord_mask),
    )
    state = SingleSiteState(jnp.asarray(x0), logdensity(MODEL, data, jnp.asarray(x0), None, terms))
    xs = [x0[:, :, c].astype(np.float64) for c in range(C)]
    total_acc = 0
    for t, key in enumerate(jax.random.split(jax.random.key(4), 4)):
        state, info = sweep(key, state, jnp.asarray(scales)[:, None], jnp.asarray(classes), data.coord_mask)
        rnd = coloured_randomness(key, classes.shape, 2, (C,), order, jnp.float32, prop.n_aux, prop.n_shared_aux)
        for c in range(C):
            xs[c], acc = _numpy_coloured_sweep(kernel, xs[c], classes, rnd, c, scales, n)
            np.testing.assert_array_equal(np.asarray(info.accepted.sum(0))[:, c], acc, err_msg=f"sweep {t} chain {c}")
            np.testing.assert_allclose(np.asarray(state.position[:, :, c]), xs[c], atol=2e-4, rtol=0)
            total_acc += acc.sum()
        assert np.all(np.asarray(info.proposed.sum(0))[free] == 1) and np.all(
            np.asarray(info.proposed)[:, pp.fixed] == 0
        )
    assert 0 < total_acc < 4 * C * len(free)
    np.testing.assert_allclose(
        np.asarray(state.logdensity), np.asarray(logdensity(MODEL, data, state.position, None, terms)), rtol=1e-5
    )


# ---------------------------------------------------------------------------
# (c) the exact target: a Gaussian Markov random field on a ring, and the sequential sweep
# ---------------------------------------------------------------------------


def _ring_mrf(n_sites=6, d=2, seed=0, coupling=0.9):
    """Precision of a ring MRF on sites (site_dim d): strong neighbour coupling, exact covariance."""
    rng = np.random.default_rng(seed)
    prec = np.zeros((n_sites * d, n_sites * d))
    for i in range(n_sites):
        for a in range(d):
            prec[i * d + a, i * d + a] = 2.5 + rng.uniform(0, 1)
        j = (i + 1) % n_sites
        coup = rng.uniform(-coupling, coupling, (d, d))
        prec[i * d : (i + 1) * d, j * d : (j + 1) * d] = coup
        prec[j * d : (j + 1) * d, i * d : (i + 1) * d] = coup.T
    assert np.all(np.linalg.eigvalsh(prec) > 0)
    mu = rng.normal(size=(n_sites, d)) * 3
    return mu, prec


def _mrf_fns(mu, prec):
    n_sites, d = mu.shape
    P = jnp.asarray(prec, jnp.float32)
    m = jnp.asarray(mu, jnp.float32)
    blocks = P.reshape(n_sites, d, n_sites, d)

    def logp(x):
        z = (x - m[..., None]).reshape(n_sites * d, -1)
        return -0.5 * jnp.einsum("ic,ij,jc->c", z, P, z)

    def delta(x, i, new):  # local: reads row i of the precision (the site's ring neighbours)
        z = x - m[..., None]
        zi_new = new - m[i][:, None]
        zi = z[i]
        cross = jnp.einsum("ajb,jbc->ac", blocks[i], z) - jnp.einsum("ab,bc->ac", blocks[i, :, i], zi)
        pii = blocks[i, :, i]
        q = lambda v: jnp.einsum("ac,ab,bc->c", v, pii, v)
        return -0.5 * (q(zi_new) - q(zi)) - jnp.sum((zi_new - zi) * cross, axis=0)

    return logp, delta


@functools.partial(jax.jit, static_argnums=(0, 5))
def _run(sweep, key, state, scales, sites, n):
    return jax.lax.scan(lambda st, k: (sweep(k, st, scales, sites)[0], None), state, jax.random.split(key, n))[0]


def test_coloured_sweep_samples_a_ring_mrf_exactly_and_agrees_with_the_sequential_sweep():
    """6-site ring (2 colours... greedy gives 2 or 3), 2-D sites: means and variances of iid final states
    against the exact Gaussian (MC sd stated in the module doc), and the two-sample z against the
    sequential systematic sweep."""
    mu, prec = _ring_mrf()
    n_sites, d = mu.shape
    cov = np.linalg.inv(prec)
    logp, delta = _mrf_fns(mu, prec)
    g = nx.cycle_graph(n_sites)
    classes = colour_classes(g)
    check_colouring(g, classes, n_sites)
    assert classes.shape[0] in (2, 3)
    Cn = 4000
    x0 = jnp.asarray(np.random.default_rng(1).normal(size=(n_sites, d, Cn)) * 4, jnp.float32)
    scales = jnp.full((n_sites, 1), 0.9, jnp.float32)
    algo = coloured(delta, logp, order="shuffle")
    st = _run(algo.step, jax.random.key(2), algo.init(x0), scales, jnp.asarray(classes), 200)
    x = np.asarray(st.position).reshape(n_sites * d, Cn).T.astype(np.float64)
    sd = np.sqrt(np.diag(cov))
    zm = (x.mean(0) - mu.reshape(-1)) / (sd / math.sqrt(Cn))
    zv = (x.var(0, ddof=1) - sd**2) / (sd**2 * math.sqrt(2 / (Cn - 1)))
    assert np.all(np.abs(zm) < 4.5), zm
    assert np.all(np.abs(zv) < 4.5), zv
    # neighbour correlations (what a class holding two neighbours would get wrong): Fisher z, sd 1/sqrt(C-3)
    emp = np.corrcoef(x.T)
    true = cov / np.outer(sd, sd)
    iu = np.triu_indices(n_sites * d, 1)
    zc = (np.arctanh(emp[iu]) - np.arctanh(true[iu])) * math.sqrt(Cn - 3)
    assert np.all(np.abs(zc) < 4.5), zc
    np.testing.assert_allclose(np.asarray(st.logdensity), np.asarray(logp(st.position)), rtol=1e-4, atol=1e-3)
    # the sequential single-site sweep on the same target: two-sample z of the means
    seq = jax.jit(build_sweep(delta, order="systematic"))
    st2 = _run(seq, jax.random.key(3), init(x0, logp), scales, jnp.arange(n_sites), 200)
    x2 = np.asarray(st2.position).reshape(n_sites * d, Cn).T.astype(np.float64)
    z2 = (x.mean(0) - x2.mean(0)) / (sd * math.sqrt(2 / Cn))
    assert np.all(np.abs(z2) < 4.5), z2


def test_a_class_holding_two_neighbours_is_detected_by_the_exact_target():
    """Power: two tightly coupled 1-D sites (sd of x1 - x2 = 0.2, marginal sd ~1) put in ONE class
    (a wrong colouring): each accepts against the other's old value, so x1 - x2 spreads too wide;
    the variance z against the exact value is far outside the 4.5 tolerance used above.  The
    right colouring (two classes) passes the same check."""
    prec = np.array([[1.0 + 25.0, -25.0], [-25.0, 1.0 + 25.0]])
    mu = np.zeros((2, 1))
    cov = np.linalg.inv(prec)
    logp, delta = _mrf_fns(mu, prec)
    Cn = 4000
    x0 = jnp.asarray(np.random.default_rng(1).normal(size=(2, 1, Cn)), jnp.float32)
    sweep = build_coloured_sweep(delta)
    var_d = cov[0, 0] + cov[1, 1] - 2 * cov[0, 1]
    z = {}
    for name, classes in (("one class", [[0, 1]]), ("two classes", [[0], [1]])):
        st = _run(
            sweep,
            jax.random.key(2),
            init(x0, logp),
            jnp.full((2, 1), 0.3, jnp.float32),
            jnp.asarray(classes, jnp.int32),
            300,
        )
        x = np.asarray(st.position)[:, 0, :].astype(np.float64)
        dd = x[0] - x[1]
        z[name] = (dd.var(ddof=1) - var_d) / (var_d * math.sqrt(2 / (Cn - 1)))
    assert abs(z["two classes"]) < 4.5, z
    assert abs(z["one class"]) > 10, z


@pytest.mark.slow
def test_pslp_coloured_sweep_and_patch_moves_end_to_end():
    """PSLPSettings.sweep = 'coloured' (with patch moves) runs every stage of the iterative algorithm
    on a sparse network and localizes it as well as a small budget allows; bad settings are named."""
    from sensorcal_jax.localization import localize_batch

    sim = simulate_range_network(4, n_sensors=24, n_beacons=4, sensing_range=45.0)
    st = PSLPSettings(
        n_particles=4,
        sensors_per_iteration=8,
        sweeps_per_stage=60,
        final_sweeps=60,
        n_draws=4,
        thin=2,
        sweep="coloured",
        patch_moves=0.1,
    )
    post = localize_batch([sim], settings=st, seed=1, progress=False)[0]
    oracle = localize_batch(
        [sim],
        settings=PSLPSettings(n_particles=4, final_sweeps=10, n_draws=2, thin=1, start="truth", tune_windows=1),
        seed=1,
        progress=False,
    )[0]
    assert len(oracle.stage_history) == 1  # the truth start runs the final stage only
    free = ~post.fixed
    err = np.linalg.norm(post.samples.mean((0, 1))[free] - post.truth[free], axis=1)
    assert np.median(err) < 5.0, err  # area 100, sqrt-distance noise: a localized network
    np.testing.assert_allclose(
        post.samples[..., post.fixed, :],
        np.broadcast_to(post.truth[post.fixed], post.samples[..., post.fixed, :].shape),
        atol=1e-4,
    )
    assert len(post.stage_history) > 2  # stages ran (the classes serve every active set)
    with pytest.raises(ValueError, match="sweep must be one of"):
        PSLPSettings(sweep="parallel")
    with pytest.raises(ValueError, match="'truth' \\(an oracle\\)"):
        PSLPSettings(start="oracle")
    with pytest.raises(ValueError, match="patch_moves must be a number >= 0"):
        PSLPSettings(patch_moves=-1)
    with pytest.raises(ValueError, match="patch_radius must be a positive integer"):
        PSLPSettings(patch_radius=0)
