"""The Laplace HMC move of the range model (localization.range.laplace, PSLP ``laplace_moves``).

* the O(readings) pair Hessian equals ``jax.hessian`` of the model's own log density (float64);
* the reflective drift equals its NumPy reference on random walls and momenta, keeps every coordinate in
  its box, and the reflective leapfrog is reversible;
* HMC with it samples a correlated Gaussian truncated to a box: moments against quadrature;
* PSLP with ``laplace_moves`` on a small network, and what bad settings get.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sensorcal_jax.localization.range import laplace as rl
from sensorcal_jax.models.range import MeasurementModel, build_range_data, logdensity


def _network(seed, n=10, n_fixed=3, p_zero=0.1, negative=False):
    rng = np.random.default_rng(seed)
    model = MeasurementModel("gaussian_sqrt", c=0.5)
    truth = rng.uniform(0.0, 10.0, (n, 2))
    d = np.linalg.norm(truth[:, None] - truth[None], axis=-1)
    r = model.sample(rng, np.maximum(d, 0.05))
    r = np.where(rng.random((n, n)) < p_zero, 0.0, r)  # censored readings
    r = np.where(rng.random((n, n)) < 0.2, np.nan, r)
    np.fill_diagonal(r, np.nan)
    fixed = np.zeros(n, bool)
    fixed[:n_fixed] = True
    lower, upper = np.full((n, 2), -1.0), np.full((n, 2), 11.0)
    data = build_range_data(
        r, fixed, lower, upper, k_pad=n - 1, max_range=8.0 if negative else None, negative_information=negative
    )
    return model, data, truth, fixed


def _as64(data):
    return jax.tree_util.tree_map(
        lambda a: jnp.asarray(a, jnp.float64) if jnp.issubdtype(jnp.asarray(a).dtype, jnp.floating) else a, data
    )


@functools.partial(jax.jit, static_argnums=(0, 4))
def _jax_hessian(model, d64, x, free, negative):
    """``jax.hessian`` of the negative log density over the free nodes' coordinates at x, as one compiled program
    (shared by the cases of one shape; op by op it compiled every operation of the Hessian's trace)."""

    def f(v):
        pos = x.at[free].set(v.reshape(-1, 2))
        return -logdensity(model, d64, pos[..., None], None, (True, negative))[0]

    return jax.hessian(f)(x[free].reshape(-1))


@pytest.mark.parametrize("seed,negative", [(0, False), (1, True), (2, False)])
def test_pair_hessian_equals_jax_hessian(seed, negative):
    model, data, truth, fixed = _network(seed, negative=negative)
    rng = np.random.default_rng(seed + 10)
    x = truth + rng.normal(0, 0.3, truth.shape)  # not the truth: residuals make the tangential terms matter
    free = np.flatnonzero(~fixed)
    assert np.any(np.asarray(data.ccount) > 0)  # censored readings present
    H = rl.pair_hessian(data, x, fixed, model)
    with jax.enable_x64(True):
        ref = np.asarray(_jax_hessian(model, _as64(data), jnp.asarray(x), jnp.asarray(free), negative))
    np.testing.assert_allclose(H, ref, rtol=1e-7, atol=1e-8 * np.abs(ref).max())


def test_laplace_factor_whitens_the_hessian_and_refuses_bad_input():
    model, data, truth, fixed = _network(3, n=12)
    x = truth.copy()
    S, which = rl.laplace_factor(data, x, fixed, model)
    free = np.flatnonzero(~fixed)
    assert S.shape == (24, 2 * free.size)
    assert np.all(S[:6] == 0)  # the fixed nodes' rows
    H, _, _ = rl.laplace_precision(data, x, fixed, model)
    rows = (2 * free[:, None] + np.arange(2)).reshape(-1)
    np.testing.assert_allclose(S[rows].T @ H @ S[rows], np.eye(2 * free.size), atol=1e-8)
    assert which in ("hessian", "fisher")
    with pytest.raises(ValueError, match="offered up to 5"):
        rl.laplace_factor(data, x, fixed, model, max_free=5)
    with pytest.raises(ValueError, match="finite of shape"):
        rl.laplace_factor(data, np.full_like(x, np.nan), fixed, model)
    # a sensor with no reading at all: the precision is singular, and the error names it
    r = np.full((4, 4), np.nan)
    r[0, 1] = r[1, 0] = 3.0
    r[0, 2] = r[2, 0] = 4.0
    r[1, 2] = r[2, 1] = 5.0
    d2 = build_range_data(
        r, np.array([True, True, False, False]), np.full((4, 2), -1.0), np.full((4, 2), 11.0), k_pad=3
    )
    with pytest.raises(ValueError, match=r"nodes \[3\] have no reading"):
        rl.laplace_factor(d2, np.array([[0, 0], [3, 0], [0, 4], [5, 5]], float), np.array([1, 1, 0, 0], bool), model)


def _random_walls(seed, F=4, m=6):
    rng = np.random.default_rng(seed)
    S = rng.normal(size=(m, F))
    S[0] = 0.0  # a coordinate the move leaves alone
    lo, hi = -rng.uniform(0.5, 2.0, m), rng.uniform(0.5, 2.0, m)
    y0 = rng.uniform(lo * 0.5, hi * 0.5)
    return S, y0, lo, hi, rng


def test_reflective_drift_matches_numpy_and_stays_in_the_box():
    n_reflected = 0
    with jax.enable_x64(True):
        for seed in range(12):
            S, y0, lo, hi, rng = _random_walls(seed)
            d0, p = np.zeros(S.shape[1]), rng.normal(size=S.shape[1]) * 3.0
            tau = rng.uniform(0.2, 2.0)
            d, q, ok = rl.reflective_drift(
                jnp.asarray(S), jnp.asarray(y0), jnp.asarray(lo), jnp.asarray(hi), jnp.asarray(d0), jnp.asarray(p), tau
            )
            dr, qr, okr = rl.numpy_reflective_drift(S, y0, lo, hi, d0, p, tau)
            assert bool(ok) == okr
            np.testing.assert_allclose(np.asarray(d), dr, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(np.asarray(q), qr, rtol=1e-10, atol=1e-12)
            y = y0 + S @ dr
            assert np.all(y >= lo - 1e-9) and np.all(y <= hi + 1e-9)
            n_reflected += not np.allclose(qr, p)
            # kinetic energy is kept by a reflection
            np.testing.assert_allclose(np.sum(qr**2), np.sum(p**2), rtol=1e-10)
    assert n_reflected >= 6  # the walls were met, not just avoided


def test_reflective_verlet_is_reversible():
    from blackjax.mcmc.integrators import IntegratorState

    with jax.enable_x64(True):
        S, y0, lo, hi, rng = _random_walls(5)
        S, y0, lo, hi = map(jnp.asarray, (S, y0, lo, hi))
        logd = lambda d: -0.5 * jnp.sum((y0 + S @ d) ** 2 * jnp.arange(1.0, 7.0))
        step = rl.reflective_verlet(S, y0, lo, hi)(logd, None)
        d0 = jnp.zeros(4)
        st = IntegratorState(d0, jnp.asarray(rng.normal(size=4)) * 3.0, logd(d0), jax.grad(logd)(d0))
        s = st
        for _ in range(20):
            s = step(s, 0.15)
        assert not np.allclose(np.asarray(s.position), 0.0)
        s = s._replace(momentum=-s.momentum)
        for _ in range(20):
            s = step(s, 0.15)
        np.testing.assert_allclose(np.asarray(s.position), np.asarray(d0), atol=1e-9)
        np.testing.assert_allclose(np.asarray(s.momentum), -np.asarray(st.momentum), atol=1e-9)


def test_reflective_hmc_samples_a_truncated_gaussian():
    """A correlated 2-D Gaussian cut by a box it overlaps heavily: E[y] and E[y^2] from 64 HMC chains (reflective
    leapfrog, whitened by a square root of the untruncated covariance) against a 600 x 600 grid quadrature; the
    Monte Carlo error from the spread of the chains' own estimates."""
    import blackjax

    C = np.array([[1.0, 0.8], [0.8, 1.0]])
    lo, hi = np.array([-0.4, -1.5]), np.array([1.8, 0.6])
    g = [np.linspace(lo[k], hi[k], 600) for k in range(2)]
    Y = np.stack(np.meshgrid(*g, indexing="ij"), -1)
    w = np.exp(-0.5 * np.einsum("...i,ij,...j->...", Y, np.linalg.inv(C), Y))
    w /= w.sum()
    ref = np.array(
        [(w * Y[..., 0]).sum(), (w * Y[..., 1]).sum(), (w * Y[..., 0] ** 2).sum(), (w * Y[..., 1] ** 2).sum()]
    )
    S = jnp.asarray(np.linalg.cholesky(C))
    Ci = jnp.asarray(np.linalg.inv(C))

    with jax.enable_x64(True):

        def one_chain(key):
            def step(y, k):
                logd = lambda d: -0.5 * (y + S @ d) @ Ci @ (y + S @ d)
                hmc = blackjax.hmc(
                    logd,
                    step_size=0.3,
                    inverse_mass_matrix=jnp.ones(2),
                    num_integration_steps=5,
                    integrator=rl.reflective_verlet(S, y, jnp.asarray(lo), jnp.asarray(hi)),
                )
                s1, info = hmc.step(k, hmc.init(jnp.zeros(2)))
                y = jnp.where(info.is_accepted, y + S @ s1.position, y)
                return y, y

            _, ys = jax.lax.scan(step, jnp.array([0.5, -0.2]), jax.random.split(key, 1500))
            return ys[200:]

        ys = np.asarray(jax.jit(jax.vmap(one_chain))(jax.random.split(jax.random.PRNGKey(0), 64)))
    est = np.concatenate([ys.mean(1), (ys**2).mean(1)], axis=1)  # (64, 4) per chain
    assert np.all(ys[..., 0] >= lo[0] - 1e-9) and np.all(ys[..., 1] <= hi[1] + 1e-9)
    se = est.std(0, ddof=1) / np.sqrt(est.shape[0])
    assert np.all(np.abs(est.mean(0) - ref) < 5 * se), (est.mean(0), ref, se)
    assert np.all(se < 0.02)  # the test has power: a 0.1 bias would be > 5 se


@pytest.fixture(scope="module")
def laplace_run():
    from sensorcal_jax.io.ranges import validate_range_data
    from sensorcal_jax.localization.range.pslp import PSLPSettings, localize_batch
    from sensorcal_jax.sim.range_network import simulate_range_network

    probs = [
        validate_range_data(
            simulate_range_network(
                seed=s, n_sensors=60, n_beacons=4, area=100.0, sensing_range=35.0, beacon_spread=(15, 35)
            )
        )
        for s in (3, 4)
    ]
    st = PSLPSettings(
        algorithm="standard",
        start="map",
        n_particles=4,
        final_sweeps=10,
        n_draws=6,
        thin=2,
        tune_windows=3,
        tune_window_sweeps=4,
        sweep="coloured",
        laplace_moves=2,
        laplace_steps=5,
    )
    return probs, st, localize_batch(probs, settings=st, seed=1, progress=False)


def test_pslp_laplace_moves_run_and_report(laplace_run):
    probs, st, posts = laplace_run
    for p, post in zip(probs, posts):
        ki = post.kernel_info
        assert ki["kernel"] == "laplace_hmc" and ki["leapfrog_steps"] == 5 and ki["moves_per_sweep"] == 2
        assert ki["moves"] == 2 * (12 + 10 + 12)  # every sweep of the stage: tuning, burn-in, draws
        assert 0.05 < ki["acceptance"] < 1.0 and ki["step_size"] > 0
        assert ki["precision"] in ("hessian", "fisher")
        assert post.scales.shape == (p.n_nodes,) and post.acceptance.shape == (p.n_nodes,)
        s = post.samples  # (P, D, N, 2)
        anchors = np.broadcast_to(p.positions[p.anchors].astype(s.dtype), s[:, :, p.anchors].shape)
        np.testing.assert_array_equal(s[:, :, p.anchors], anchors)  # the beacons never move
        lo, hi = p.area
        assert np.all(s >= lo - 1e-4) and np.all(s <= hi + 1e-4)
        # the per-draw acceptance counts the HMC trajectories with the site moves
        assert post.draw_acceptance.shape == (4, 6) and np.all((post.draw_acceptance > 0) & (post.draw_acceptance <= 1))
        assert post.summary()["final_kernel"]["kernel"] == "laplace_hmc"


@pytest.mark.slow
def test_pslp_laplace_moves_same_seed_same_draws(laplace_run):
    from sensorcal_jax.localization.range.pslp import localize_batch

    probs, st, posts = laplace_run
    again = localize_batch(probs[:1] + probs[1:], settings=st, seed=1, progress=False)
    np.testing.assert_array_equal(again[0].samples, posts[0].samples)


def test_laplace_settings_are_checked():
    from sensorcal_jax.localization.range.pslp import PSLPSettings

    with pytest.raises(ValueError, match="laplace_moves needs start 'map' or 'truth'"):
        PSLPSettings(laplace_moves=1)
    with pytest.raises(ValueError, match="not of final_moves 'nuts'"):
        PSLPSettings(laplace_moves=1, start="map", final_moves="nuts")
    with pytest.raises(ValueError, match="laplace_moves must be a non-negative integer"):
        PSLPSettings(laplace_moves=-1, start="map")
    with pytest.raises(ValueError, match="laplace_moves must be a non-negative integer"):
        PSLPSettings(laplace_moves=0.5, start="map")
    with pytest.raises(ValueError, match="laplace_steps must be a positive integer"):
        PSLPSettings(laplace_moves=1, laplace_steps=0, start="map")


def test_adaptation_takes_a_target_per_component():
    from sensorcal_jax.mcmc.adaptation import scale_adaptation

    ad = scale_adaptation(target=np.array([0.44, 0.65]), alpha=0.5, delta=0.0)
    st = ad.update(ad.init(jnp.ones(2)), jnp.array([44.0, 44.0]), jnp.array([100.0, 100.0]))
    # the first sits at its target (kept), the second is below its own (shrinks)
    assert float(st.scale[0]) == pytest.approx(1.0) and float(st.scale[1]) < 1.0
    with pytest.raises(ValueError, match="target acceptance"):
        scale_adaptation(target=np.array([0.44, 1.2]))
