"""The JAX single-site sweep == the NumPy reference kernel on the Ch.6 benchmark's configuration.

``experiments/bench_pslp.py`` times ``NumpyRangeKernel.sweep`` against the JAX kernel on
the Fig. 6.3 posterior: unlimited range, directional readings, ``gaussian_sqrt`` (c = 1,
with censored readings), 4 beacons pinned, the free nodes' box widened to [-1e4, 1e4],
no active mask, systematic scan, and two proposals: the Gaussian random walk and the
PSLP default ``ring_proposal(data, None, 0.1, 0.1, 0.1, model)``.  Here the same set-up
on a smaller network (4 beacons + 12 sensors, same area): the NumPy kernel, fed the
random numbers the JAX sweep drew (``sweep_randomness``), makes the same decisions and
ends within float32 rounding of the JAX chain, sweep after sweep.  tests/test_range_model.py
checks the same on sparse networks with active masks, other models and random scans.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sensorcal_jax.io.ranges import validate_range_data
from sensorcal_jax.localization.range.proposals import ring_proposal
from sensorcal_jax.localization.range.pslp import PSLPSettings, prepare_problem
from sensorcal_jax.localization.range.reference import NumpyRangeKernel
from sensorcal_jax.mcmc.single_site import SingleSiteState, build_sweep, gaussian_site_proposal, sweep_randomness
from sensorcal_jax.models.range import MeasurementModel, build_range_data, data_terms, local_delta, logdensity
from sensorcal_jax.sim import simulate_range_network

C = 4  # chains
N_SWEEPS = 3
MODEL = MeasurementModel("gaussian_sqrt")
TERMS = (True, False)


@functools.cache
def _problem(seed, init_sd):
    """The benchmark's posterior, smaller: box-free data, starting states near the truth, per-site scales."""
    sim = simulate_range_network(seed, n_sensors=12, n_beacons=4, sensing_range=None, directional=True)
    # a censored reading (r = 0: a Gaussian draw truncated at 0), as the benchmark's network has, on the
    # closest pair of sensors (where one is likeliest)
    d = np.linalg.norm(sim["positions"][:, None] - sim["positions"][None], axis=-1) + np.eye(16) * 1e9
    d[:4] = d[:, :4] = 1e9
    i, j = np.unravel_index(np.argmin(d), d.shape)
    sim["ranges"][i, j] = 0.0
    prob = validate_range_data(sim)
    pp = prepare_problem(prob, PSLPSettings())
    lo = np.where(pp.fixed[:, None], pp.lower, -1e4)
    hi = np.where(pp.fixed[:, None], pp.upper, 1e4)
    data = build_range_data(prob.ranges, pp.fixed, lo, hi, directional=True, coord_mask=pp.coord_mask)
    rng = np.random.default_rng(seed)
    free = np.flatnonzero(~pp.fixed)
    x0 = np.repeat(pp.truth[:, :, None], C, axis=2)
    x0[free] += rng.normal(0, init_sd, (free.size, 2, C))
    scales = rng.uniform(0.5, 3.0, prob.n_nodes)
    return prob, pp, lo, hi, data, free, x0.astype(np.float32), scales.astype(np.float32)


@functools.partial(jax.jit, static_argnums=(0,))
def _sweeps(ring, data, key, pos, scales, sites):
    """N_SWEEPS JAX sweeps (systematic scan) and the random numbers each consumed."""
    terms = TERMS
    prop = ring_proposal(data, None, 0.1, 0.1, 0.1, MODEL) if ring else gaussian_site_proposal
    sweep = build_sweep(lambda x, i, new: local_delta(MODEL, data, x, i, new, None, terms), "systematic", proposal=prop)
    state = SingleSiteState(pos, logdensity(MODEL, data, pos, None, terms))
    out = []
    for k in jax.random.split(key, N_SWEEPS):
        state, info = sweep(k, state, scales[:, None], sites, data.coord_mask)
        rnd = sweep_randomness(k, sites, 2, pos.shape[2:], "systematic", pos.dtype, prop.n_aux, prop.n_shared_aux)
        out.append((state.position, info.accepted.sum(0), info.accepted, rnd))
    return out, state.logdensity, logdensity(MODEL, data, state.position, None, terms)


def _replay(seed, ring, aux_mode="as_drawn", init_sd=1.0):
    """JAX sweeps vs the NumPy kernel on the same random numbers; returns what the replay saw."""
    prob, pp, lo, hi, data, free, x0, scales = _problem(seed, init_sd)
    assert data_terms(data) == TERMS  # censored readings, no negative information: the benchmark's terms
    p = 0.1 if ring else 0.0
    kernel = NumpyRangeKernel(
        MODEL, prob.ranges, lo, hi, directional=True, p_rotate=p, p_reflect=p, p_trilat=p, coord_mask=pp.coord_mask
    )
    out, running, final = _sweeps(
        ring, data, jax.random.PRNGKey(seed), jnp.asarray(x0), jnp.asarray(scales), jnp.asarray(free, jnp.int32)
    )
    xs = [x0[:, :, c].astype(np.float64) for c in range(C)]
    seen = dict(margin=np.inf, decisions=0, accepted=0, moves=set(), accepted_moves=np.zeros(4))
    for t, (pos, acc_site, acc_move, rnd) in enumerate(out):
        site, noise, aux, log_u = (np.asarray(v, np.float64) for v in rnd)
        site = site.astype(int)
        if aux_mode == "zeros":  # the random walk given aux = zeros(S, 4) instead of the (S, 0) it draws
            aux = np.zeros((site.size, 4, C))
        for c in range(C):
            X = xs[c].copy()  # step-by-step float64 replay, for the decision margins and move types
            for s, i in enumerate(site):
                a = aux[s, :, c] if aux.shape[1] else np.zeros(4)
                new, mv, log_h = kernel.propose(X, i, noise[s, :, c], a, scales[i])
                delta = kernel.local_delta(X, i, new) + log_h
                seen["moves"].add(int(mv))
                if np.isfinite(delta):
                    seen["margin"] = min(seen["margin"], abs(log_u[s, c] - delta))
                if log_u[s, c] < delta:
                    X[i] = new
            xs[c], acc_np, _ = kernel.sweep(xs[c], site, noise[:, :, c], aux[:, :, c], log_u[:, c], scales)
            np.testing.assert_array_equal(xs[c], X)
            np.testing.assert_array_equal(np.asarray(acc_site)[:, c], acc_np, err_msg=f"sweep {t} chain {c}")
            np.testing.assert_allclose(
                np.asarray(pos[:, :, c]), xs[c], atol=2e-4, rtol=0, err_msg=f"sweep {t} chain {c}"
            )
            seen["decisions"] += site.size
            seen["accepted"] += int(acc_np.sum())
        seen["accepted_moves"] += np.asarray(acc_move).sum(axis=(1, 2))[:4] if ring else 0
    # float32 JAX can only flip a decision whose margin |log u - delta| is below ~1e-4 here
    assert seen["margin"] > 1e-3, f"seed {seed}: a near-tie decision (margin {seen['margin']:.2e}); pick another"
    # the running log density the sweep carries equals the density of where the chains ended
    np.testing.assert_allclose(np.asarray(running), np.asarray(final), rtol=1e-5)
    return seen


@pytest.mark.parametrize("aux_mode", ["as_drawn", "zeros"])
def test_random_walk_sweep_matches_numpy_on_the_bench_configuration(aux_mode):
    seen = _replay(1, ring=False, aux_mode=aux_mode)
    assert 0 < seen["accepted"] < seen["decisions"]  # both accepts and rejects were compared
    assert seen["moves"] == {0}  # a pure random walk, with either aux


def test_ring_sweep_with_trilateration_matches_numpy_on_the_bench_configuration():
    # started far from the truth (sd 8 per coordinate), where trilateration jumps are accepted
    seen = _replay(2, ring=True, init_sd=8.0)
    assert 0 < seen["accepted"] < seen["decisions"]
    assert seen["moves"] == {0, 1, 2, 3}  # random walk, rotation, reflection and trilateration all ran
    assert seen["accepted_moves"][3] > 0  # some trilateration jumps (with their Hastings factor) were accepted
