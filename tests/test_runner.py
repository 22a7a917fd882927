"""The mcmc runner: its schedule against a hand-written loop, tuning, the stop rule, a Gaussian target.

Statistical checks state their Monte Carlo error: means against the ESS-based MCSE
over (chain, draw), acceptance rates against the binomial sd, with bands of 4.5 sd
(a correct sampler fails one in ~150,000 runs; seeds are fixed, so the tests are
deterministic).
"""

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sensorcal_jax.mcmc import diagnostics, runner
from sensorcal_jax.mcmc.adaptation import scale_adaptation
from sensorcal_jax.mcmc.moves import MoveInfo, add_info, move_info, scan_moves, zero_info
from sensorcal_jax.mcmc.moves import kernel as move_kernel
from sensorcal_jax.mcmc.single_site import single_site

WIDTHS = np.array([0.1, 1.0, 10.0])  # independent N(mu_i, w_i^2) sites, site_dim 1
MU = np.array([1.0, -2.0, 5.0])


def _gaussian(widths=WIDTHS, mu=MU):
    w = jnp.asarray(widths, jnp.float32)[:, None, None]
    m = jnp.asarray(mu, jnp.float32)[:, None, None]

    def logp(x):  # (3, 1, C) -> (C,)
        return -0.5 * jnp.sum(((x - m) / w) ** 2, axis=(0, 1))

    def delta(x, i, new):
        return -0.5 * jnp.sum(((new - m[i]) / w[i]) ** 2 - ((x[i] - m[i]) / w[i]) ** 2, axis=0)

    algo = single_site(delta, logp, order="systematic")
    sites = jnp.arange(len(widths))
    return algo, (lambda k, st, sc: algo.step(k, st, sc[:, None], sites))


COUNTS = runner.acceptance_counts(move=0, pool_axes=-1)


def _tuning(n_windows, window):
    return runner.Tuning(scale_adaptation(target=0.44, alpha=0.5, delta=0.03), n_windows, window, COUNTS)


def test_fixed_schedule_equals_hand_written_loop():
    """Same key, same draws: the schedule is tuning (split 0), burn-in (split 1), draws (split 2), step j of a
    phase with fold_in(phase key, j)."""
    algo, kern = _gaussian()
    C, n_win, win, n_burn, n_draws, thin = 8, 3, 4, 5, 6, 2
    x0 = jnp.asarray(np.random.default_rng(0).normal(size=(3, 1, C)), jnp.float32)
    tuning = _tuning(n_win, win)
    key = jax.random.key(42)

    @jax.jit
    def go(key, x0, n_burn, thin):
        return runner.run(
            kern,
            key,
            algo.init(x0),
            jnp.ones(3),
            n_draws=n_draws,
            thin=thin,
            burn_in=n_burn,
            tuning=tuning,
            counts=COUNTS,
            extract=lambda s: s.position,
        )

    res = go(key, x0, jnp.int32(n_burn), jnp.int32(thin))  # burn-in and thin traced

    step, update = jax.jit(kern), jax.jit(tuning.adaptation.update)
    k_tune, k_burn, k_draw = jax.random.split(key, 3)
    st, ad = algo.init(x0), tuning.adaptation.init(jnp.ones(3))
    for kw in jax.random.split(k_tune, n_win):
        acc = prop = 0.0
        for j in range(win):
            st, info = step(jax.random.fold_in(kw, j), st, ad.scale)
            acc, prop = acc + info.accepted[0].sum(-1), prop + info.proposed[0].sum(-1)
        ad = update(ad, acc, prop)
    acc = prop = 0.0
    for j in range(n_burn):
        st, info = step(jax.random.fold_in(k_burn, j), st, ad.scale)
        acc, prop = acc + info.accepted[0].sum(-1), prop + info.proposed[0].sum(-1)
    ld_burn = jnp.mean(st.logdensity)
    draws = []
    for kd in jax.random.split(k_draw, n_draws):
        for j in range(thin):
            st, info = step(jax.random.fold_in(kd, j), st, ad.scale)
            acc, prop = acc + info.accepted[0].sum(-1), prop + info.proposed[0].sum(-1)
        draws.append(st.position)
    np.testing.assert_array_equal(np.asarray(res.params), np.asarray(ad.scale))
    np.testing.assert_array_equal(np.asarray(res.draws), np.stack([np.asarray(d) for d in draws]))
    np.testing.assert_array_equal(np.asarray(res.stats[0]), np.asarray(acc))
    np.testing.assert_array_equal(np.asarray(res.stats[1]), np.asarray(prop))
    assert res.tune_trace.shape == (n_win,) and res.burnin_trace.shape == (1,)
    np.testing.assert_allclose(float(res.burnin_trace[0]), float(ld_burn), rtol=1e-6)
    # the state's running log density is the log density of its position (init computes it, steps add deltas)
    np.testing.assert_allclose(
        np.asarray(res.state.logdensity), np.asarray(algo.init(res.state.position).logdensity), rtol=1e-4, atol=1e-3
    )
    # vmapped over keys (independent problems): one run per key, the same as the unbatched ones
    keys = jax.random.split(jax.random.key(7), 2)
    batched = jax.vmap(lambda k: go(k, x0, jnp.int32(n_burn), jnp.int32(thin)).draws)(keys)
    np.testing.assert_array_equal(
        np.asarray(batched[1]), np.asarray(go(keys[1], x0, jnp.int32(n_burn), jnp.int32(thin)).draws)
    )


def test_tuning_reaches_target_and_draws_match_the_gaussian():
    """Widths spanning two decades: each site's tuned scale follows its width, its acceptance reaches the target;
    the draws' means and variances match the target within their MC error."""
    algo, kern = _gaussian()
    C, n_draws = 64, 400
    x0 = jnp.asarray(
        MU[:, None, None] + 3 * WIDTHS[:, None, None] * np.random.default_rng(1).normal(size=(3, 1, C)), jnp.float32
    )
    res = jax.jit(
        lambda k, x: runner.run(
            kern,
            k,
            algo.init(x),
            jnp.ones(3),
            n_draws=n_draws,
            thin=2,
            burn_in=50,
            tuning=_tuning(40, 5),
            counts=COUNTS,
            extract=lambda s: s.position,
        )
    )(jax.random.key(3), x0)
    acc, prop = np.asarray(res.stats[0]), np.asarray(res.stats[1])
    rate = acc / prop
    # binomial sd of a rate over >= 50 000 proposals (correlated, so x3): < 0.007; the dead band is +-0.03
    assert np.all(np.abs(rate - 0.44) < 0.03 + 4.5 * 3 * math.sqrt(0.25 / prop.min())), rate
    ratio = np.asarray(res.params) / WIDTHS
    assert np.all((ratio > 1.0) & (ratio < 4.0)), ratio
    draws = runner.chains_last(np.asarray(res.draws, np.float64))  # (chain, draw, 3)
    z = (draws.mean((0, 1)) - MU) / diagnostics.mcse_mean(draws)
    assert np.all(np.abs(z) < 4.5), z
    sq = (draws - MU) ** 2
    z2 = (sq.mean((0, 1)) - WIDTHS**2) / diagnostics.mcse_mean(sq)
    assert np.all(np.abs(z2) < 4.5), z2


def test_plateau_burn_in_then_draws():
    """Burn-in ends at the first step whose mean log density does not increase (min/max bounded)."""
    algo, kern = _gaussian()
    C = 16
    x0 = jnp.asarray(MU[:, None, None] + 30 * WIDTHS[:, None, None] * np.ones((3, 1, C)), jnp.float32)
    scales = jnp.asarray(WIDTHS * 2.0, jnp.float32)
    for lo, hi in ((1, 60), (1, 3), (10, 60)):
        plateau = runner.Plateau(lo, hi)
        res = jax.jit(  # one compiled program per run (run eagerly, each loop and operation compiles apart)
            partial(runner.run, kern, n_draws=5, thin=3, burn_in=plateau, counts=COUNTS)
        )(jax.random.key(0), algo.init(x0), scales)
        nb = int(res.n_burnin)
        trace = np.asarray(res.burnin_trace)
        assert lo <= nb <= hi and trace.shape == (hi + 1,)
        assert np.all(np.isfinite(trace[: nb + 1])) and np.all(np.isnan(trace[nb + 1 :]))
        if lo == 1:
            assert np.all(np.diff(trace[:nb]) > 0)  # discarded while the trace increased
        assert nb == hi or nb == lo or trace[nb] <= trace[nb - 1]
        assert res.draws.position.shape == (5, 3, 1, C)
        # every step after the burn-in is counted: proposals = (burn-in + draws * thin) * chains per site
        np.testing.assert_array_equal(np.asarray(res.stats[1]), (nb + 15) * C)


def test_draw_counts_are_recorded_per_draw_on_both_burn_in_paths():
    """``draw_counts`` (here per chain, pooled over sites) is summed over each draw's ``thin`` steps: the hand-
    written loop's counts on the fixed schedule; on a Plateau burn-in the draws' counts add up to the sampling
    phase's proposals (thin steps x sites per chain and draw) and never exceed them."""
    algo, kern = _gaussian()
    C, n_burn, n_draws, thin = 4, 3, 5, 2
    x0 = jnp.asarray(np.random.default_rng(2).normal(size=(3, 1, C)), jnp.float32)
    per_chain = runner.acceptance_counts(move=0, pool_axes=0)
    key, scales = jax.random.key(5), jnp.asarray([0.3, 2.0, 30.0], jnp.float32)  # rates far from 0 and 1
    res = runner.run(
        kern,
        key,
        algo.init(x0),
        scales,
        n_draws=n_draws,
        thin=thin,
        burn_in=n_burn,
        counts=COUNTS,
        draw_counts=per_chain,
    )
    _, k_burn, k_draw = jax.random.split(key, 3)
    st, step = algo.init(x0), jax.jit(kern)  # one compiled step for the hand-written loop
    for j in range(n_burn):
        st, _ = step(jax.random.fold_in(k_burn, j), st, scales)
    acc, prop = [], []
    for kd in jax.random.split(k_draw, n_draws):
        a = p = 0.0
        for j in range(thin):
            st, info = step(jax.random.fold_in(kd, j), st, scales)
            a, p = a + info.accepted[0].sum(0), p + info.proposed[0].sum(0)
        acc.append(a)
        prop.append(p)
    np.testing.assert_array_equal(np.asarray(res.draw_stats[0]), np.stack(acc))
    np.testing.assert_array_equal(np.asarray(res.draw_stats[1]), np.stack(prop))
    assert 0 < np.asarray(res.draw_stats[0]).sum() < np.asarray(res.draw_stats[1]).sum()
    assert runner.run(kern, key, algo.init(x0), scales, n_draws=2, counts=COUNTS).draw_stats is None
    res = runner.run(
        kern,
        key,
        algo.init(x0 + 50.0),
        scales,
        n_draws=n_draws,
        thin=thin,
        burn_in=runner.Plateau(2, 20),
        counts=COUNTS,
        draw_counts=per_chain,
    )
    a, p = np.asarray(res.draw_stats[0]), np.asarray(res.draw_stats[1])
    assert a.shape == p.shape == (n_draws, C)
    np.testing.assert_array_equal(p, thin * 3)
    assert np.all(a <= p) and 0 < a.sum() < p.sum()
    # the draws' acceptances are part of the run's totals (which also hold the burn-in's)
    assert a.sum() <= float(np.asarray(res.stats[0]).sum())
    # sample_until: per-draw counts over every chunk, adding up to its totals (it has no burn-in)
    rule = runner.StopRule("psrf", 0.0, runner.chains_last, 4, 8)  # a threshold no R-hat is below: two chunks
    out = runner.sample_until(
        kern,
        key,
        algo.init(x0),
        scales,
        rule,
        thin=thin,
        counts=COUNTS,
        draw_counts=per_chain,
        extract=lambda s: s.position,
    )
    a, p = (np.asarray(x) for x in out.draw_stats)
    assert a.shape == p.shape == (8, C) and out.draws.shape[0] == 8
    np.testing.assert_array_equal(p, thin * 3)
    assert a.sum() == float(np.asarray(out.stats[0]).sum()) and p.sum() == float(np.asarray(out.stats[1]).sum())


def _bimodal(sep):
    """One site, x ~ 0.5 N(-sep, 1) + 0.5 N(sep, 1) per chain."""

    def logp(x):
        v = x[0, 0]
        return jnp.logaddexp(-0.5 * (v - sep) ** 2, -0.5 * (v + sep) ** 2)

    algo = single_site(lambda x, i, new: logp(x.at[i].set(new)) - logp(x), logp)
    return algo, lambda k, st, sc: algo.step(k, st, sc, jnp.arange(1))


@pytest.mark.parametrize("diagnostic", ["psrf", "split_rhat"])
def test_stop_rule_stops_when_chains_agree_and_continues_when_they_do_not(diagnostic):
    algo, kern = _bimodal(25.0)
    rule = runner.stop_rule(diagnostic, chunk_draws=50, max_draws=200)
    assert rule.threshold == {"psrf": 1.2, "split_rhat": 1.01}[diagnostic]
    # chains started in one mode: they agree, the rule holds after the first chunk
    x0 = jnp.full((1, 1, 4), 25.0) + jnp.asarray(np.random.default_rng(0).normal(size=(1, 1, 4)), jnp.float32)
    out = runner.sample_until(
        kern, jax.random.key(1), algo.init(x0), jnp.ones(1), rule, thin=5, extract=lambda s: s.position
    )
    assert out.converged and len(out.values) <= 2 and out.values[-1] < rule.threshold
    assert out.draws.shape == (50 * len(out.values), 1, 1, 4)
    # chains started in both modes never cross (25 sd apart): the rule never holds, drawing stops at the cap
    x0 = jnp.asarray([[[-25.0, 25.0, -25.0, 25.0]]])
    out = runner.sample_until(
        kern, jax.random.key(1), algo.init(x0), jnp.ones(1), rule, thin=5, extract=lambda s: s.position
    )
    assert not out.converged and len(out.values) == 4 and min(out.values) > 1.5  # rank-based R-hat: ~1.75 at most
    assert out.draws.shape == (200, 1, 1, 4) and int(np.asarray(out.stats[1]).sum()) == 200 * 5 * 4
    # the draws continue the chains: chunk i + 1 starts where chunk i ended (no restart from x0)
    assert np.all(np.sign(out.draws[:, 0, 0]) == np.sign(np.asarray(x0[0, 0])))


def test_validation_errors():
    algo, kern = _gaussian()
    st = algo.init(jnp.zeros((3, 1, 2)))
    with pytest.raises(ValueError, match="burn_in"):
        runner.run(kern, jax.random.key(0), st, jnp.ones(3), n_draws=2, burn_in=-1, counts=COUNTS)
    with pytest.raises(ValueError, match="thin"):
        runner.run(kern, jax.random.key(0), st, jnp.ones(3), n_draws=2, thin=-2, counts=COUNTS)
    with pytest.raises(ValueError, match="n_draws"):
        runner.run(kern, jax.random.key(0), st, jnp.ones(3), n_draws=-1, counts=COUNTS)
    with pytest.raises(ValueError, match="n_draws"):
        runner.run(kern, jax.random.key(0), st, jnp.ones(3), n_draws=2.5, counts=COUNTS)
    with pytest.raises(ValueError, match="tuning"):
        runner.run(kern, jax.random.key(0), st, jnp.ones(3), n_draws=2, tuning=(1, 2), counts=COUNTS)
    with pytest.raises(ValueError, match="window_steps"):
        runner.run(kern, jax.random.key(0), st, jnp.ones(3), n_draws=2, tuning=_tuning(2, 0), counts=COUNTS)
    with pytest.raises(ValueError, match="min_steps"):
        runner.run(kern, jax.random.key(0), st, jnp.ones(3), n_draws=2, burn_in=runner.Plateau(5, 2), counts=COUNTS)
    with pytest.raises(ValueError, match="move"):
        runner.acceptance_counts(move=-1)
    with pytest.raises(ValueError, match="diagnostic"):
        runner.stop_rule("ess")
    with pytest.raises(ValueError, match="threshold"):
        runner.stop_rule("psrf", threshold=0.9)
    with pytest.raises(ValueError, match="chunk_draws"):
        runner.stop_rule("psrf", chunk_draws=2)
    with pytest.raises(ValueError, match="max_draws"):
        runner.stop_rule("psrf", chunk_draws=50, max_draws=10)
    with pytest.raises(ValueError, match="rule"):
        runner.sample_until(kern, jax.random.key(0), st, jnp.ones(3), (1.2, 10))
    with pytest.raises(ValueError, match="chain axis"):
        runner.chains_last(np.zeros(3))


def test_move_infos_compose():
    """Two moves, each writing its own row of (n_moves, C); a scan of moves sums them; kernel() draws the noise."""

    def up(x, u):
        new = x + 1
        return new, move_info(0, 2, (u > 0.5).astype(jnp.int32), jnp.ones(2, jnp.int32), jnp.ones(2, jnp.int32))

    def down(x, u):
        return x - 1, move_info(1, 2, jnp.zeros(2, jnp.int32), jnp.ones(2, jnp.int32), 2 * jnp.ones(2, jnp.int32))

    x, info = scan_moves(up, jnp.zeros(2), (jnp.array([0.2, 0.7, 0.9]),), zero_info(2, (2,)))
    x, info = scan_moves(down, x, (jnp.zeros(1),), info)
    assert isinstance(info, MoveInfo) and info.accepted.shape == (2, 2)
    np.testing.assert_array_equal(np.asarray(x), [2.0, 2.0])
    np.testing.assert_array_equal(np.asarray(info.accepted), [[2, 2], [0, 0]])
    np.testing.assert_array_equal(np.asarray(info.proposed), [[3, 3], [1, 1]])
    np.testing.assert_array_equal(np.asarray(info.candidates), [[3, 3], [2, 2]])
    np.testing.assert_array_equal(np.asarray(add_info(info, info).proposed), [[6, 6], [2, 2]])
    k = move_kernel(up, lambda key, x: (jax.random.uniform(key),))
    x2, i2 = k(jax.random.key(0), jnp.zeros(2))
    np.testing.assert_array_equal(np.asarray(x2), [1.0, 1.0])
    with pytest.raises(ValueError, match="move"):
        move_info(2, 2, 0, 0, 0)


def test_vmapped_restarts_with_the_stop_rule():
    """Restarts on a leading axis (vmap_kernel): restart r equals the unbatched kernel with split(key, R)[r], and
    the stop rule reads them as chains (select puts the restart axis first)."""
    algo, kern = _bimodal(25.0)
    R = 3
    x0 = jnp.asarray(25.0 + np.random.default_rng(2).normal(size=(R, 1, 1, 2)), jnp.float32)
    states = jax.vmap(algo.init)(x0)
    vk = runner.vmap_kernel(kern)
    out, info = jax.jit(vk)(jax.random.key(4), states, jnp.ones(1))
    one, _ = jax.jit(kern)(jax.random.split(jax.random.key(4), R)[2], algo.init(x0[2]), jnp.ones(1))
    np.testing.assert_array_equal(np.asarray(out.position[2]), np.asarray(one.position))
    assert info.accepted.shape == (R, 1, 1, 2)
    # (draw, R, 1, 1, 2) -> chains = R x 2 trailing chains
    select = lambda d: np.moveaxis(np.asarray(d)[:, :, 0, 0, :], 0, -1).reshape(R * 2, -1)[..., None]
    res = runner.sample_until(
        vk,
        jax.random.key(5),
        states,
        jnp.ones(1),
        runner.stop_rule("psrf", select=select, chunk_draws=40, max_draws=120),
        thin=3,
        counts=runner.acceptance_counts(0, pool_axes=None),
        extract=lambda s: s.position,
    )
    assert res.converged and res.draws.shape[1:] == (R, 1, 1, 2)


@pytest.mark.parametrize("diagnostic", ["psrf", "split_rhat"])
def test_stop_value_leaves_out_a_coordinate_fixed_in_every_draw_but_not_a_stuck_chain(diagnostic):
    fn = runner._DIAGNOSTICS[diagnostic][0]
    rng = np.random.default_rng(0)
    x = rng.normal(size=(4, 100, 2))  # (chain, draw, coord): coordinate 1 mixes, coordinate 0 replaced below
    mixing = float(np.max(np.asarray(fn(x[..., 1:]))))
    fixed = x.copy()
    fixed[..., 0] = 0.25  # one value everywhere: known exactly, 0 / 0 in the diagnostic
    assert np.isnan(np.asarray(fn(fixed))[0])
    assert runner._max_diagnostic(fn, fixed) == pytest.approx(mixing)
    stuck = x.copy()
    stuck[..., 0] = np.arange(4)[:, None]  # each chain constant at its own value: not converged
    assert runner._max_diagnostic(fn, stuck) > 10 or np.isinf(runner._max_diagnostic(fn, stuck))
    nan = x.copy()
    nan[0, 5, 0] = np.nan  # a non-finite draw is not "fixed": the diagnostic refuses it, naming it
    with pytest.raises(ValueError, match="non-finite"):
        runner._max_diagnostic(fn, nan)
    assert runner._max_diagnostic(fn, np.zeros((4, 10, 3))) == 1.0


def test_a_second_call_with_the_same_kernel_reuses_the_compiled_program():
    algo, kern = _gaussian()
    kernel = lambda k, st, p: kern(k, st, p[0])
    st = algo.init(jnp.zeros((3, 1, 2)))
    rule = runner.stop_rule("psrf", chunk_draws=10, max_draws=10)
    extract = lambda s: s.position
    for _ in range(2):
        runner.warm_up(kernel, jax.random.key(0), st, jnp.ones(3), None, 5, None)
        runner.sample_until(kernel, jax.random.key(1), st, (jnp.ones(3), None), rule, extract=extract)
    counts = runner.acceptance_counts()
    fns = [runner._warm_up_steps(kernel, counts), runner._chunk_fn(kernel, extract, counts, 10, 1, False, None)]
    assert len({id(f) for f in fns}) == 2  # one warm-up program, one chunk program, each compiled once
    assert all(f._cache_size() == 1 for f in fns)
