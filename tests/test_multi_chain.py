"""sample_chains runs any blackjax kernel on many chains (vmap) inside one scan."""

import blackjax
import jax
import jax.numpy as jnp
import numpy as np

from sensorcal_jax.mcmc import diagnostics, sample_chains


def test_sample_chains_with_blackjax_rmh_gaussian():
    cov = np.array([[2.0, 0.8], [0.8, 1.0]])
    prec = jnp.asarray(np.linalg.inv(cov), jnp.float32)
    logdensity = lambda x: -0.5 * x @ prec @ x
    rmh = blackjax.additive_step_random_walk(logdensity, blackjax.mcmc.random_walk.normal(1.3 * jnp.ones(2)))
    C = 32
    states = jax.vmap(rmh.init)(jnp.asarray(np.random.default_rng(0).normal(size=(C, 2)) * 3, jnp.float32))
    run = jax.jit(lambda k, s: sample_chains(rmh.step, k, s, n_samples=300, thin=2))
    burned, burn_draws, _ = run(jax.random.key(0), states)  # burn-in, discarded
    # the start is over-dispersed (sd 3 against target sds 1.4 and 1): the burn-in has something to discard
    assert np.all(np.asarray(states.position).var(0) > 2.5 * np.diag(cov))
    # sampling continues every chain from its burned-in state: its first draw is thin = 2 steps from there
    final, draws, acc = run(jax.random.key(1), burned)
    step2 = jax.jit(jax.vmap(rmh.step))
    k_first = jax.random.split(jax.random.split(jax.random.key(1), 300)[0], 2)
    s = burned
    for k in k_first:
        s, _ = step2(jax.random.split(k, C), s)
    np.testing.assert_array_equal(np.asarray(s.position), np.asarray(draws[:, 0]))
    np.testing.assert_array_equal(np.asarray(burn_draws[:, -1]), np.asarray(burned.position))
    draws = np.asarray(draws, np.float64)
    assert draws.shape == (C, 300, 2)
    assert np.all((np.asarray(acc) > 0.2) & (np.asarray(acc) < 0.8))
    z = draws.mean((0, 1)) / diagnostics.mcse_mean(draws)
    assert np.all(np.abs(z) < 4.5), z
    v = draws.reshape(-1, 2).var(0)
    # variance of a sample variance with effective size ESS: var * sqrt(2 / ESS)
    ess = diagnostics.ess(draws, method="mean")
    assert np.all(np.abs(v - np.diag(cov)) < 4.5 * np.diag(cov) * np.sqrt(2 / ess)), (v, ess)
    assert diagnostics.max_psrf(draws) < 1.05
