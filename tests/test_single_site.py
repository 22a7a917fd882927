"""Correctness of the single-site Metropolis kernel and the scale adaptation.

Statistical tests use many independent chains run side by side in the trailing
axis; the final states of independent chains are independent draws, so their
Monte Carlo error is the plain sd / sqrt(n_chains) (stated per test), and each
test sits well outside it (|z| < 4.5 for a test that passes ~always when the
kernel is right, while the typical bug moves the moments by tens of sigmas).
"""

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from sensorcal_jax.mcmc import diagnostics
from sensorcal_jax.mcmc.adaptation import scale_adaptation
from sensorcal_jax.mcmc.single_site import (
    SiteProposal,
    build_sweep,
    init,
    sweep_randomness,
)


@partial(jax.jit, static_argnums=(0, 5))
def _run(sweep, key, state, scales, sites, n):
    def body(st, k):
        st, info = sweep(k, st, scales, sites)
        return st, (info.accepted.sum((0, -1)), info.proposed.sum((0, -1)))

    return jax.lax.scan(body, state, jax.random.split(key, n))


def gaussian_logp(mu, prec):
    """log density of a Gaussian over sites x dims, positions (n_sites, d, C) -> (C,)."""
    n_sites, d = mu.shape

    def logp(x):
        z = (x - mu[..., None]).reshape(n_sites * d, -1)
        return -0.5 * jnp.einsum("ic,ij,jc->c", z, prec, z)

    return logp


def delta_of(logp):
    """The local delta of a full log density (for tests: O(N) per site, exact)."""
    return lambda x, i, new: logp(x.at[i].set(new)) - logp(x)


@pytest.mark.parametrize("order", ["systematic", "random"])
def test_gaussian_target_moments(order):
    rng = np.random.default_rng(0)
    n_sites, d = 3, 2
    a = rng.normal(size=(6, 6))
    cov = a @ a.T / 6 + 0.3 * np.eye(6)
    mu = rng.normal(size=(n_sites, d)) * 3
    logp = gaussian_logp(jnp.asarray(mu, jnp.float32), jnp.asarray(np.linalg.inv(cov), jnp.float32))
    sweep = jax.jit(build_sweep(delta_of(logp), order=order))
    C = 4000
    x0 = jnp.asarray(rng.normal(size=(n_sites, d, C)) * 5, jnp.float32)
    state = init(x0, logp)
    sd = np.sqrt(np.diag(cov)).reshape(n_sites, d)
    state, _ = _run(
        sweep,
        jax.random.key(1),
        state,
        jnp.asarray(sd, jnp.float32)[:, :1].repeat(1, 1) * 1.5,
        jnp.arange(n_sites),
        300,
    )
    x = np.asarray(state.position).reshape(6, C).T  # iid draws (independent chains)
    # means: MC sd of the mean = sd / sqrt(C)
    z_mean = (x.mean(0) - mu.reshape(-1)) / (np.sqrt(np.diag(cov)) / math.sqrt(C))
    assert np.all(np.abs(z_mean) < 4.5), z_mean
    # variances: sd of the sample variance ~ var * sqrt(2 / (C - 1))
    var = x.var(0, ddof=1)
    z_var = (var - np.diag(cov)) / (np.diag(cov) * math.sqrt(2 / (C - 1)))
    assert np.all(np.abs(z_var) < 4.5), z_var
    # correlations: Fisher z transform, sd 1 / sqrt(C - 3)
    emp = np.corrcoef(x.T)
    true = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    iu = np.triu_indices(6, 1)
    z_cor = (np.arctanh(emp[iu]) - np.arctanh(true[iu])) * math.sqrt(C - 3)
    assert np.all(np.abs(z_cor) < 4.5), z_cor


def test_banana_target_with_ess_zscore():
    """Banana x1 ~ N(0, s1^2), x2 | x1 ~ N(b (x1^2 - s1^2), 1): E[x2] = 0, Var[x2] = 1 + 2 b^2 s1^4.

    One site per coordinate (site_dim = 1).  z-scores use the ESS-based MCSE over
    (chain, draw), as blackjax's own tests do.
    """
    s1, b = 2.0, 0.25

    def logp(x):
        x1, x2 = x[0, 0], x[1, 0]
        return -0.5 * x1**2 / s1**2 - 0.5 * (x2 - b * (x1**2 - s1**2)) ** 2

    def delta(x, i, new):
        return logp(x.at[i].set(new)) - logp(x)

    sweep = jax.jit(build_sweep(delta, order="systematic"))
    C, n = 64, 3000
    rng = np.random.default_rng(3)
    state = init(jnp.asarray(rng.normal(size=(2, 1, C)) * 3, jnp.float32), logp)
    state, _ = _run(sweep, jax.random.key(0), state, jnp.array([[2.5], [1.5]], jnp.float32), jnp.arange(2), 500)

    def body(st, k):
        st, _ = sweep(k, st, jnp.array([[2.5], [1.5]], jnp.float32), jnp.arange(2))
        return st, st.position[:, 0, :]

    _, draws = jax.lax.scan(body, state, jax.random.split(jax.random.key(5), n))
    draws = np.transpose(np.asarray(draws), (2, 0, 1)).astype(np.float64)  # (chain, draw, 2)
    mcse = diagnostics.mcse_mean(draws)
    z = (draws.mean((0, 1)) - np.array([0.0, 0.0])) / mcse
    assert np.all(np.abs(z) < 4.5), z
    # second moments: treat x^2 as the quantity, MCSE from its own ESS
    sq = draws**2
    z2 = (sq.mean((0, 1)) - np.array([s1**2, 1 + 2 * b**2 * s1**4])) / diagnostics.mcse_mean(sq)
    assert np.all(np.abs(z2) < 4.5), z2
    assert diagnostics.max_psrf(draws) < 1.05


def test_discrete_target_chi_square():
    """3 sites with values {0,1,2}, an Ising-like coupling; uniform-other-value proposal.

    Final states of 6000 independent chains after 60 sweeps are iid draws; a
    chi-square test on the 27 states against the exact distribution.
    """
    J = jnp.array([[0.0, 0.8, -0.5], [0.8, 0.0, 0.3], [-0.5, 0.3, 0.0]])
    h = jnp.array([0.2, -0.4, 0.1])

    def logp(x):  # x: (3, 1, C) floats holding integers
        v = x[:, 0, :]
        return 0.5 * jnp.einsum("ic,ij,jc->c", v, J, v) + jnp.einsum("ic,i->c", v, h)

    def delta(x, i, new):
        return logp(x.at[i].set(new)) - logp(x)

    def prop_fn(position, i, cur, noise, aux, scale, cm):
        step = jnp.where(aux[0] < 0.5, 1.0, 2.0)  # uniform over the two other values
        new = jnp.mod(cur + step[None], 3.0)
        z = jnp.zeros(cur.shape[1:])
        return new, z, z.astype(jnp.int32)

    proposal = SiteProposal(prop_fn, n_aux=1, n_moves=1)
    sweep = jax.jit(build_sweep(delta, order="random", proposal=proposal))
    C = 6000
    state = init(jnp.zeros((3, 1, C)), logp)
    state, _ = _run(sweep, jax.random.key(7), state, jnp.ones((3, 1)), jnp.arange(3), 60)
    v = np.asarray(state.position)[:, 0, :].astype(int)
    idx = v[0] * 9 + v[1] * 3 + v[2]
    counts = np.bincount(idx, minlength=27)
    grid = np.array(np.meshgrid(range(3), range(3), range(3), indexing="ij")).reshape(3, -1).astype(float)
    lp = np.asarray(logp(jnp.asarray(grid[:, None, :]))).astype(np.float64)
    p = np.exp(lp - lp.max())
    p /= p.sum()
    chi2, pval = stats.chisquare(counts, p * counts.sum())
    assert pval > 1e-3, (chi2, pval)
    # and a wrong target is rejected by the same test (the test has power)
    p_wrong = np.roll(p, 1)
    assert stats.chisquare(counts, p_wrong * counts.sum())[1] < 1e-6


def test_acceptance_counts_and_invalid_order():
    logp = gaussian_logp(jnp.zeros((2, 2)), jnp.eye(4))
    delta = delta_of(logp)
    with pytest.raises(ValueError, match="order"):
        build_sweep(delta, order="diagonal")
    sweep = jax.jit(build_sweep(delta, order="systematic"))
    st = init(jnp.zeros((2, 2, 5)), logp)
    st2, info = sweep(jax.random.key(0), st, jnp.ones((2, 1)), jnp.arange(2))
    assert info.proposed.shape == (1, 2, 5) and np.all(np.asarray(info.proposed) == 1)
    assert np.all((np.asarray(info.accepted) == 0) | (np.asarray(info.accepted) == 1))
    moved = np.any(np.asarray(st2.position) != 0, axis=1)  # (2, 5)
    assert np.array_equal(moved, np.asarray(info.accepted[0]) > 0)
    with pytest.raises(ValueError, match="position"):
        init(jnp.zeros(3), logp)
    with pytest.raises(ValueError, match="logdensity_fn must be callable"):
        init(jnp.zeros((2, 2, 5)), jnp.zeros(5))
    with pytest.raises(ValueError, match="one value per chain"):
        init(jnp.zeros((2, 2, 5)), lambda x: jnp.zeros(3))


def test_fixed_sites_never_move():
    logp = gaussian_logp(jnp.zeros((3, 2)), jnp.eye(6))
    sweep = jax.jit(build_sweep(delta_of(logp), order="random"))
    st = init(jnp.ones((3, 2, 4)), logp)
    st, _ = _run(sweep, jax.random.key(0), st, jnp.ones((3, 1)), jnp.array([0, 2]), 20)
    assert np.all(np.asarray(st.position)[1] == 1.0)


def test_scale_adaptation_reaches_target():
    """Per-component (multiplicative) tuning on a Gaussian whose widths span two decades."""
    widths = jnp.array([0.1, 1.0, 10.0])
    prec = jnp.diag(jnp.repeat(1.0 / widths**2, 2))
    logp = gaussian_logp(jnp.zeros((3, 2)), prec)
    sweep = jax.jit(build_sweep(delta_of(logp), order="systematic"))
    C = 200
    st = init(jnp.zeros((3, 2, C)), logp)
    adapt = scale_adaptation(target=0.44, alpha=0.5, delta=0.03)
    ad = adapt.init(jnp.ones(3))
    key = jax.random.key(0)
    for _ in range(60):
        key, k = jax.random.split(key)
        st, (acc, prop) = _run(sweep, k, st, ad.scale[:, None], jnp.arange(3), 5)
        ad = adapt.update(ad, acc.sum(0), prop.sum(0))
    st, (acc, prop) = _run(sweep, key, st, ad.scale[:, None], jnp.arange(3), 50)
    rate = np.asarray(acc.sum(0) / prop.sum(0))
    # acceptance rate over 50 x 200 proposals: binomial sd ~ 0.005; the band is +-0.03
    assert np.all(np.abs(rate - 0.44) < 0.06), rate
    ratio = np.asarray(ad.scale) / np.asarray(widths)
    assert np.all((ratio > 1.0) & (ratio < 4.0)), ratio  # the scale tracks each width


def test_thesis_rule_is_the_literal_formula():
    """Ch.7 §3.3: Sigma' = Sigma (1 - a) - C a (rate < L - d), Sigma (1 - a) + C a (rate > L + d), else Sigma."""
    ad = scale_adaptation(target=0.4, alpha=0.2, delta=0.05, rule="thesis", C=2.0, min_scale=0.01)
    st = ad.init(jnp.array([1.0, 1.0, 1.0, 3.0]))
    st = ad.update(st, jnp.array([10.0, 40.0, 90.0, 10.0]), jnp.array([100.0, 100.0, 100.0, 100.0]))
    cov = np.asarray(st.scale) ** 2
    np.testing.assert_allclose(cov, [max(1 * 0.8 - 0.4, 1e-4), 1.0, 1 * 0.8 + 0.4, max(9 * 0.8 - 0.4, 1e-4)], rtol=1e-6)
    # always-high acceptance pulls Sigma to C (the rule's fixed point)
    for _ in range(200):
        st = ad.update(st, jnp.full(4, 99.0), jnp.full(4, 100.0))
    np.testing.assert_allclose(np.asarray(st.scale) ** 2, 2.0, rtol=1e-4)


def test_adaptation_validation():
    for kw in [dict(target=1.5), dict(alpha=0.0), dict(delta=-1), dict(rule="foo")]:
        with pytest.raises(ValueError):
            scale_adaptation(**kw)


def test_sweep_randomness_orders():
    r = sweep_randomness(jax.random.key(0), jnp.array([3, 5, 7]), 2, (4,), "systematic", n_aux=2)
    assert np.array_equal(np.asarray(r.site), [3, 5, 7])
    assert r.noise.shape == (3, 2, 4) and r.aux.shape == (3, 2, 4) and r.log_u.shape == (3, 4)
    r = sweep_randomness(jax.random.key(0), jnp.array([3, 5, 7]), 2, (4,), "random")
    assert set(np.asarray(r.site).tolist()) <= {3, 5, 7}
    assert np.all(np.asarray(r.log_u) <= 0)


def test_shuffle_order_visits_every_site_once_per_sweep():
    from sensorcal_jax.mcmc.single_site import sweep_randomness

    sites = jnp.arange(3, 23, dtype=jnp.int32)
    seen = set()
    for s in range(5):
        r = sweep_randomness(jax.random.PRNGKey(s), sites, 2, (3,), "shuffle")
        assert sorted(np.asarray(r.site).tolist()) == list(range(3, 23))  # a permutation: once each
        seen.add(tuple(np.asarray(r.site).tolist()))
    assert len(seen) == 5  # and a different round each sweep


def test_full_density_delta_equals_local_delta_chain():
    """local_delta=None (delta from the full density) runs the same chain as an exact local delta."""
    from sensorcal_jax.mcmc.single_site import build_sweep, init

    prec = jnp.asarray([1.0, 4.0, 0.25])

    def logd(pos):  # independent Gaussian sites, pos (3, 2, chains)
        return -0.5 * jnp.sum(prec[:, None, None] * pos**2, axis=(0, 1))

    def local(pos, i, new):
        return -0.5 * prec[i] * (jnp.sum(new**2, 0) - jnp.sum(pos[i] ** 2, 0))

    st = init(jnp.ones((3, 2, 4)), logd)
    a = build_sweep(local, order="shuffle")
    b = build_sweep(None, order="shuffle", logdensity_fn=logd)
    sa, sb = st, st
    for k in range(20):
        key = jax.random.PRNGKey(k)
        sa, _ = a(key, sa, jnp.full(3, 1.5), jnp.arange(3))
        sb, _ = b(key, sb, jnp.full(3, 1.5), jnp.arange(3))
    np.testing.assert_allclose(np.asarray(sa.position), np.asarray(sb.position), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(np.asarray(sb.logdensity), np.asarray(logd(sb.position)), rtol=1e-6)
    with pytest.raises(ValueError, match="local_delta or logdensity_fn"):
        build_sweep(None)
