"""The block (whole-position) preconditioned random walk and the host-loop warm-up of mcmc."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sensorcal_jax.mcmc import block, runner
from sensorcal_jax.mcmc.adaptation import scale_adaptation
from sensorcal_jax.mcmc.single_site import init

PREC = np.array([[2.0, 0.9, 0.0, 0.3], [0.9, 1.5, 0.2, 0.0], [0.0, 0.2, 1.0, 0.4], [0.3, 0.0, 0.4, 3.0]])


def logd(pos):  # (2, 2, *chains): a correlated Gaussian on the flattened 4 coordinates
    x = pos.reshape(4, -1)
    return (-0.5 * jnp.einsum("ic,ij,jc->c", x, jnp.asarray(PREC, pos.dtype), x)).reshape(pos.shape[2:])


def _numpy_replay(pos, S, scale, eps, log_u):
    """Plain NumPy block Metropolis with the same noise."""
    x = np.asarray(pos, float).reshape(4, -1).copy()
    lp = -0.5 * np.einsum("ic,ij,jc->c", x, PREC, x)
    acc = np.zeros(x.shape[1], int)
    for e, lu in zip(eps, log_u):
        for c in range(x.shape[1]):
            new = x[:, c] + scale * S @ e[:, c]
            lpn = -0.5 * new @ PREC @ new
            if lu[c] < lpn - lp[c]:
                x[:, c], lp[c] = new, lpn
                acc[c] += 1
    return x.reshape(np.shape(pos)), acc


def test_block_step_matches_numpy_replay():
    with jax.enable_x64(True):
        S = np.linalg.cholesky(np.linalg.inv(PREC))
        pos = jax.random.normal(jax.random.PRNGKey(0), (2, 2, 3), jnp.float64)
        st = init(pos, logd)
        noise = block.block_noise(jax.random.PRNGKey(1), 25, 4, (3,), jnp.float64)
        out, info = block.block_rw_step(logd, jnp.asarray(S), st, 1.3, noise)
        ref, acc = _numpy_replay(pos, S, 1.3, np.asarray(noise.eps), np.asarray(noise.log_u))
        np.testing.assert_allclose(np.asarray(out.position), ref, rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(info.accepted[0]), acc)
        assert 0 < acc.sum() < 75  # some accepted, some rejected
        np.testing.assert_allclose(np.asarray(out.logdensity), np.asarray(logd(out.position)), rtol=1e-12)
    with pytest.raises(ValueError, match="sqrt_cov must have shape"):
        block.block_rw_step(logd, jnp.eye(3), st, 1.0, block.block_noise(jax.random.PRNGKey(2), 1, 3, (3,)))


def test_block_chain_samples_the_target():
    """Moments of 4000 draws x 64 chains against the exact covariance; MC error from the chains' spread."""
    S = jnp.asarray(np.linalg.cholesky(np.linalg.inv(PREC)), jnp.float32)
    k = block.block_rw_kernel(logd, S, n_moves=5)
    st = init(jnp.zeros((2, 2, 64)), logd)
    st, draws, _, _ = jax.jit(
        lambda key, s: runner.draw(k, key, s, 0.9, 400, 1, lambda i: i.accepted.sum(), lambda s: s.position)
    )(jax.random.PRNGKey(3), st)
    x = np.asarray(draws).reshape(400, 4, 64)[100:]
    cov = np.einsum("dic,djc->ij", x, x) / (x.shape[0] * x.shape[2])
    target = np.linalg.inv(PREC)
    per_chain = np.einsum("dic,djc->cij", x, x) / x.shape[0]
    se = per_chain.std(0) / np.sqrt(64)  # chains are independent: the spread of their estimates
    assert np.all(np.abs(cov - target) < 5 * se + 1e-3), (cov, target, se)


def test_warm_up_tunes_toward_target_and_is_deterministic():
    S = jnp.asarray(np.linalg.cholesky(np.linalg.inv(PREC)), jnp.float32)
    bk = block.block_rw_kernel(logd, S, n_moves=4)

    def kernel(key, st, params):
        scales, _ = params
        st, info = bk(key, st, scales[0])
        return st, info

    counts = runner.acceptance_counts(0, pool_axes=-1)
    tuning = runner.Tuning(scale_adaptation(target=0.3), 20, 10, lambda i: tuple(x[None] for x in counts(i)))
    st0 = init(jnp.zeros((2, 2, 16)), logd)
    out = [runner.warm_up(kernel, jax.random.PRNGKey(4), st0, jnp.asarray([0.05]), tuning, 10) for _ in range(2)]
    np.testing.assert_array_equal(np.asarray(out[0][0].position), np.asarray(out[1][0].position))
    assert float(out[0][1][0]) > 0.5  # a step of 0.05 sd accepts nearly everything: the tuning widens it
    assert out[0][2].shape == (20,)


def _numpy_pcn(pos, center, L, beta, eps, log_u, lp_fn):
    """Plain NumPy preconditioned Crank-Nicolson with the same noise (whitened z = L^T (x - c))."""
    x = np.asarray(pos, float).reshape(4, -1).copy()
    c = np.asarray(center, float).reshape(4)
    acc = np.zeros(x.shape[1], int)
    for e, lu in zip(eps, log_u):
        for k in range(x.shape[1]):
            z = L.T @ (x[:, k] - c)
            zn = np.sqrt(1 - beta**2) * z + beta * e[:, k]
            new = c + np.linalg.solve(L.T, zn)
            log_a = lp_fn(new) - lp_fn(x[:, k]) + 0.5 * (zn @ zn - z @ z)
            if lu[k] < log_a:
                x[:, k] = new
                acc[k] += 1
    return x.reshape(np.shape(pos)), acc


def _quartic(x):  # a non-Gaussian target on the flattened 4 coordinates
    return -0.5 * x @ PREC @ x - 0.1 * np.sum(x**4)


def logd_quartic(pos):
    x = pos.reshape(4, -1)
    return (-0.5 * jnp.einsum("ic,ij,jc->c", x, jnp.asarray(PREC, pos.dtype), x) - 0.1 * jnp.sum(x**4, 0)).reshape(
        pos.shape[2:]
    )


def test_pcn_step_matches_numpy_replay_and_is_exact_on_its_gaussian():
    with jax.enable_x64(True):
        L = np.linalg.cholesky(PREC + 0.5 * np.eye(4))  # a reference Gaussian that is not the target
        center = np.array([0.1, -0.2, 0.0, 0.3]).reshape(2, 2)
        pos = jax.random.normal(jax.random.PRNGKey(0), (2, 2, 3), jnp.float64)
        noise = block.block_noise(jax.random.PRNGKey(1), 25, 4, (3,), jnp.float64)
        st = init(pos, logd_quartic)
        S, W = np.linalg.inv(L).T, L.T
        out, info = block.block_pcn_step(logd_quartic, center, jnp.asarray(S), jnp.asarray(W), st, 0.6, noise)
        ref, acc = _numpy_pcn(pos, center, L, 0.6, np.asarray(noise.eps), np.asarray(noise.log_u), _quartic)
        np.testing.assert_allclose(np.asarray(out.position), ref, rtol=1e-9, atol=1e-11)
        np.testing.assert_array_equal(np.asarray(info.accepted[0]), acc)
        assert 0 < acc.sum() < 75
        # on the target that *is* its reference Gaussian every proposal is accepted, at any beta
        Lp = np.linalg.cholesky(PREC)
        st = init(pos, logd)
        out, info = block.block_pcn_step(
            logd, np.zeros((2, 2)), jnp.asarray(np.linalg.inv(Lp).T), jnp.asarray(Lp.T), st, 1.0, noise
        )
        assert int(np.asarray(info.accepted).sum()) == 75
    with pytest.raises(ValueError, match="whiten must have shape"):
        block.block_pcn_step(logd, np.zeros((2, 2)), jnp.eye(4), jnp.eye(3), st, 1.0, noise)


def test_pcn_chain_samples_a_non_gaussian_target():
    """Means of x^2 under the quartic target: pCN chains (64 x 350 draws) vs importance sampling from the
    reference Gaussian (exact weights, 400k draws); MC error from the spread of the chains' estimates."""
    rng = np.random.default_rng(0)
    Lq = np.linalg.cholesky(PREC + 0.5 * np.eye(4))
    z = rng.standard_normal((400_000, 4))
    x = np.linalg.solve(Lq.T, z.T).T
    lw = -0.5 * np.einsum("ni,ij,nj->n", x, PREC, x) - 0.1 * (x**4).sum(1) + 0.5 * (z**2).sum(1)
    w = np.exp(lw - lw.max())
    ref = (w[:, None] * x**2).sum(0) / w.sum()
    k = block.block_pcn_kernel(
        logd_quartic,
        np.zeros((2, 2)),
        jnp.asarray(np.linalg.inv(Lq).T, jnp.float32),
        jnp.asarray(Lq.T, jnp.float32),
        n_moves=3,
    )
    st = init(jnp.zeros((2, 2, 64)), logd_quartic)
    st, draws, _, _ = jax.jit(
        lambda key, s: runner.draw(k, key, s, 0.7, 400, 1, lambda i: i.accepted.sum(), lambda s: s.position)
    )(jax.random.PRNGKey(3), st)
    d = np.asarray(draws).reshape(400, 4, 64)[50:] ** 2
    per_chain = d.mean(0)  # (4, 64)
    se = per_chain.std(1) / np.sqrt(64)
    assert np.all(np.abs(per_chain.mean(1) - ref) < 5 * se + 1e-3), (per_chain.mean(1), ref, se)
