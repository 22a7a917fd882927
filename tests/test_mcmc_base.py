"""The kernel contract (mcmc/base.py): the one Metropolis test against NumPy, compose, Info, the runner's
fixed-arity results, and a new move written only from the base pieces sampling a known Gaussian."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sensorcal_jax.mcmc import base, runner
from sensorcal_jax.mcmc.moves import MoveInfo
from sensorcal_jax.mcmc.single_site import SingleSiteState, SweepInfo


def _np_metropolis(log_u, delta, log_h, new, cur, valid):
    ratio = np.where(np.isnan(delta), -np.inf, delta + log_h)
    acc = (log_u < ratio) & valid
    return np.where(acc[None, None], new, cur), acc


def test_metropolis_matches_numpy_with_nan_inf_and_hastings():
    rng = np.random.default_rng(0)
    C = 500
    delta = rng.normal(0, 2, C).astype(np.float32)
    delta[rng.random(C) < 0.1] = np.nan
    delta[rng.random(C) < 0.1] = -np.inf
    delta[rng.random(C) < 0.05] = np.inf
    log_h = rng.normal(0, 1, C).astype(np.float32)
    log_h[rng.random(C) < 0.05] = -np.inf  # +inf delta + -inf Hastings = nan: rejected
    log_u = np.log(rng.uniform(1e-38, 1, C)).astype(np.float32)
    valid = rng.random(C) < 0.9
    new = rng.normal(size=(3, 2, C)).astype(np.float32)
    cur = rng.normal(size=(3, 2, C)).astype(np.float32)
    val, acc = base.metropolis(log_u, delta, new, cur, log_h, valid=valid)
    ref_val, ref_acc = _np_metropolis(log_u, delta, log_h, new, cur, valid)
    np.testing.assert_array_equal(np.asarray(acc), ref_acc)
    np.testing.assert_array_equal(np.asarray(val), ref_val)
    assert 0 < ref_acc.sum() < C
    assert not np.any(np.asarray(acc)[np.isnan(delta)])
    # symmetric (no Hastings term), accept only, and one site (site_dim, *chains) with a (4, 5) chain grid
    acc0 = base.metropolis(log_u, delta)
    np.testing.assert_array_equal(np.asarray(acc0), np.where(np.isnan(delta), False, log_u < delta))
    lu, d = log_u[:20].reshape(4, 5), delta[:20].reshape(4, 5)
    v, a = base.metropolis(lu, d, new[0, :, :20].reshape(2, 4, 5), cur[0, :, :20].reshape(2, 4, 5))
    np.testing.assert_array_equal(
        np.asarray(v), np.where(np.asarray(a)[None], new[0, :, :20].reshape(2, 4, 5), cur[0, :, :20].reshape(2, 4, 5))
    )
    with pytest.raises(ValueError, match="both new and current"):
        base.metropolis(log_u, delta, new)


def test_info_shape_and_aliases():
    z = jnp.zeros((1, 3, 2))
    info = SweepInfo(z, z)
    assert isinstance(info, base.Info) and SweepInfo is base.Info and MoveInfo is base.Info
    assert info.candidates is None and info.extra is None and base.Info._fields[:2] == ("accepted", "proposed")
    assert len(jax.tree_util.tree_leaves(info)) == 2  # None slots are empty pytrees: vmap / scan carry them free
    m = MoveInfo(z, z, z)
    assert m.candidates is z
    assert SingleSiteState is base.State
    cat = base.concat_infos([SweepInfo(z, z), base.Info(z + 1, z + 2, extra=jnp.ones(2))])
    assert cat.accepted.shape == (2, 3, 2) and cat.candidates is None and cat.extra[0] is None


def test_init_validates():
    st = base.init(jnp.zeros((3, 2, 4)), lambda x: jnp.sum(x, (0, 1)))
    assert st.logdensity.shape == (4,)
    with pytest.raises(ValueError, match="n_sites, site_dim"):
        base.init(jnp.zeros(3), lambda x: x)
    with pytest.raises(ValueError, match="one value per chain"):
        base.init(jnp.zeros((3, 2, 4)), lambda x: jnp.sum(x))


def test_compose_splits_keys_and_params_and_collects_infos():
    seen = []

    def make(tag):
        def k(key, state, params):
            seen.append((tag, key, params))
            return state + 1, base.Info(jnp.full((1,), tag), jnp.ones((1,)))

        return k

    kern = base.compose(make(1), make(2), make(3))
    key = jax.random.key(0)
    st, infos = kern(key, jnp.zeros(()), ("a", "b", "c"))
    keys = jax.random.split(key, 3)
    assert float(st) == 3 and len(infos) == 3 and [int(i.accepted[0]) for i in infos] == [1, 2, 3]
    assert [p for _, _, p in seen] == ["a", "b", "c"]
    for (_, k, _), ref in zip(seen, keys):
        np.testing.assert_array_equal(jax.random.key_data(k), jax.random.key_data(ref))
    # the two-kernel layout of a sweep then one move: split_last, key i of split(key, 2), the infos joined
    seen.clear()
    k2 = base.compose(make(1), make(2), split=base.split_last, join=base.concat_infos)
    _, info = k2(key, jnp.zeros(()), jnp.arange(4.0))
    np.testing.assert_array_equal(seen[0][2], jnp.arange(3.0))
    assert float(seen[1][2]) == 3.0 and info.accepted.tolist() == [1, 2]
    k1, k2_ = jax.random.split(key)
    np.testing.assert_array_equal(jax.random.key_data(seen[0][1]), jax.random.key_data(k1))
    np.testing.assert_array_equal(jax.random.key_data(seen[1][1]), jax.random.key_data(k2_))
    _, infos = base.compose(make(1), make(2))(key, jnp.zeros(()), None)
    assert len(infos) == 2
    with pytest.raises(ValueError, match="2 parts for 3 kernels"):
        kern(key, jnp.zeros(()), ("a", "b"))
    with pytest.raises(ValueError):
        base.compose()


def _toy_kernel(key, state, params):
    return state, base.Info(jnp.ones((1, 2)), jnp.ones((1, 2)))


def test_runner_results_have_fixed_arity():
    st = base.State(jnp.zeros((1, 1, 2)), jnp.zeros(2))
    counts = lambda i: (i.accepted[0], i.proposed[0])
    for dc in (None, counts):
        d = runner.draw(_toy_kernel, jax.random.key(0), st, None, 3, 2, counts, draw_counts=dc)
        assert isinstance(d, runner.DrawResult) and len(d) == 4
        assert (d.draw_stats is None) == (dc is None)
        b = runner.burn_in_and_draw(
            _toy_kernel, jax.random.key(0), st, None, runner.Plateau(1, 5), 3, 2, counts, draw_counts=dc
        )
        assert isinstance(b, runner.BurnInResult) and len(b) == 6
        assert (b.draw_stats is None) == (dc is None)
        r = runner.run(_toy_kernel, jax.random.key(0), st, None, n_draws=3, counts=counts, draw_counts=dc)
        assert len(r) == len(runner.RunResult._fields) and (r.draw_stats is None) == (dc is None)
    np.testing.assert_array_equal(d.stats[0], [6.0, 6.0])
    assert d.draw_stats[0].shape == (3, 2)


def test_map_chains_methods_agree():
    f = lambda k, x: x * jax.random.normal(k, ())
    keys, xs = jax.random.split(jax.random.key(1), 4), jnp.arange(4.0)
    a = runner.map_chains(f, keys, xs, chain_method="vmap")
    b = runner.map_chains(f, keys, xs, chain_method="sequential")
    np.testing.assert_allclose(a, b, rtol=1e-6)
    with pytest.raises(ValueError, match="chain_method"):
        runner.map_chains(f, keys, xs, chain_method="pmap")


# --- a new move from base pieces only (the docs/architecture.md example) -----------------------------------


def independence_move(logdensity_fn, center, scale):
    """Independence Metropolis-Hastings from N(center, scale^2) on the whole position: base pieces only."""

    def step(key, state, params):
        k_x, k_u = jax.random.split(key)
        x = state.position
        new = center + scale * jax.random.normal(k_x, x.shape)
        new_logd = logdensity_fn(new)
        log_q = lambda y: -0.5 * jnp.sum(((y - center) / scale) ** 2, axis=(0, 1))  # (*chains,)
        log_u = jnp.log(jax.random.uniform(k_u, x.shape[2:], minval=1e-38))
        pos, acc = base.metropolis(log_u, new_logd - state.logdensity, new, x, log_q(x) - log_q(new))
        logd = jnp.where(acc, new_logd, state.logdensity)
        ones = jnp.ones_like(acc, jnp.int32)
        return base.State(pos, logd), base.Info(acc.astype(jnp.int32)[None], ones[None])

    return step


def test_a_new_move_from_base_pieces_samples_a_known_gaussian():
    """Target N(mu, sd^2) per coordinate, proposal N(0, 2^2): 1000 chains x 200 steps; the last draw of
    every chain is (near) independent, so the mean's z-score over 1000 chains is N(0, 1): |z| < 4.5
    (false alarm ~7e-6 per coordinate, 4 coordinates)."""
    mu, sd = jnp.array([[1.0, -0.5], [0.3, 0.0]]), jnp.array([[0.7, 1.2], [0.5, 1.0]])
    logd = lambda x: -0.5 * jnp.sum(((x - mu[..., None]) / sd[..., None]) ** 2, axis=(0, 1))
    kern = independence_move(logd, 0.0, 2.0)
    C = 1000
    st = base.init(jnp.zeros((2, 2, C)), logd)
    res = jax.jit(
        lambda k, s: runner.run(kern, k, s, None, n_draws=1, thin=1, burn_in=200, extract=lambda s: s.position)
    )(jax.random.key(0), st)
    x = np.asarray(res.draws[0])  # (2, 2, C)
    z = (x.mean(-1) - np.asarray(mu)) / (np.asarray(sd) / np.sqrt(C))
    assert np.all(np.abs(z) < 4.5), z
    v = x.var(-1, ddof=1) / np.asarray(sd) ** 2  # var ratio: sd of the sample variance ~ sqrt(2 / C)
    assert np.all(np.abs(v - 1) < 4.5 * np.sqrt(2 / C)), v
    acc, prop = res.stats
    assert 0.03 < float(acc.sum() / prop.sum()) < 0.9  # ~0.085 for this proposal
