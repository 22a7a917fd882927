"""The jitted stage programs of the Ch.6 sampler (one trial each, vmapped over trials by the driver in
:mod:`sensorcal_jax.localization.pslp`): the tuned ring / random-walk stage, built from the core's pieces
(the single-site or coloured sweep, then patch moves and Laplace moves by ``mcmc.base.compose``, run by
``mcmc.runner.run``), the NUTS final stage (``mcmc.runner.draw`` per particle chain), the selection of the
next LocNodes, and the stacking of the trials' tables."""

from __future__ import annotations

import dataclasses
import functools
from functools import partial

import blackjax
import jax
import jax.numpy as jnp
import numpy as np

from ...mcmc import runner
from ...mcmc.adaptation import scale_adaptation
from ...mcmc.base import compose, concat_infos, no_params, split_last
from ...mcmc.coloured import colour_classes, coloured, pad_classes
from ...mcmc.single_site import gaussian_site_proposal, single_site
from ...models.range import local_delta, logdensity
from .initial_map import refine_map
from .laplace import TARGET_ACCEPT, laplace_factor, laplace_kernel
from .proposals import patch_sweep, patch_table, ring_moves, ring_proposal
from .settings import PSLPSettings

HMC_STEP0 = 0.2  # the Laplace HMC step size (whitened units) before tuning

#: Settings no stage program reads (traced step counts, the driver's and the NUTS stage's): a stage's key has
#: them at their defaults, so settings that differ only there share one compiled program.
_NOT_IN_STAGE = (
    "algorithm",
    "n_particles",
    "sensors_per_iteration",
    "final_sweeps",
    "final_rhat",
    "final_max_chunks",
    "thin",
    "final_moves",
    "nuts_warmup",
    "nuts_thin",
    "nuts_chain_method",
    "init_scale",
    "negative_information",
    "neg_width",
    "frame",
    "allow_unconnected",
    "patch_radius",
)


def stage_key(s: PSLPSettings, ring: bool = True) -> PSLPSettings:
    """The settings a stage program is compiled for (hashable): ``s`` with what no stage reads at its default
    (``sweeps_per_stage`` 0: a traced count), the move probabilities as floats, all 0 with ``ring=False``
    (the random-walk final stage)."""
    d = PSLPSettings()
    kw = {name: getattr(d, name) for name in _NOT_IN_STAGE}
    p = (float(s.p_rotate), float(s.p_reflect), float(s.p_trilat)) if ring else (0.0, 0.0, 0.0)
    return dataclasses.replace(
        s,
        **kw,
        sweeps_per_stage=0,
        p_rotate=p[0],
        p_reflect=p[1],
        p_trilat=p[2],
        target_accept=float(s.target_accept),
        adapt_rate=float(s.adapt_rate),
    )


def _site_kernel(model, terms, s: PSLPSettings, data, active, sites, classes):
    """The single-site (or coloured) sweep ``(key, state, scales (N,))`` and its algorithm (for ``init``)."""
    delta = lambda x, i, new: local_delta(model, data, x, i, new, active, terms)
    logd = lambda x: logdensity(model, data, x, active, terms)
    ring = (s.p_rotate + s.p_reflect + s.p_trilat) > 0
    p = (s.p_rotate, s.p_reflect, s.p_trilat)
    if s.sweep == "coloured":
        proposal = ring_moves(data, active, *p, model) if ring else gaussian_site_proposal
        algo = coloured(delta, logd, order="shuffle" if s.order == "random" else "systematic", proposal=proposal)
        return lambda k, st, sc: algo.step(k, st, sc[:, None], classes, data.coord_mask), algo
    proposal = ring_proposal(data, active, *p, model) if ring else gaussian_site_proposal
    algo = single_site(delta, logd, order=s.order, proposal=proposal)
    return lambda k, st, sc: algo.step(k, st, sc[:, None], sites, data.coord_mask), algo


def _stage_kernel(model, terms, s: PSLPSettings, patch_steps, data, active, tables, n_sites):
    """The stage's kernel ``(key, state, scales)``, its algorithm, tuning counts, per-draw counts and the
    adaptation target: the sweep, then ``patch_steps`` patch moves (their counts move types n_moves, n_moves + 1
    of one Info), then ``s.laplace_moves`` Laplace moves (the last scale their step size, the info a pair)."""
    sites, classes, patches, laplace = tables  # free sites (S,); colour classes; patch table; Laplace factor S
    kernel, algo = _site_kernel(model, terms, s, data, active, sites, classes)
    if patch_steps > 0:
        patch = patch_sweep(model, data, patches, sites, patch_steps, active, terms)
        kernel = compose(kernel, patch, split=no_params(2), join=concat_infos)
    # the random-walk move (type 0) drives the scale adaptation, pooled over particles
    counts = runner.acceptance_counts(move=0, pool_axes=-1)
    draw_counts = _per_particle_counts
    target = s.target_accept
    if s.laplace_moves > 0:  # moves on the Laplace Gaussian (localization.range.laplace), its step size the last scale
        lap = laplace_kernel(model, data, laplace, s.laplace_moves, s.laplace_steps, active, terms)
        kernel = compose(kernel, lap, split=split_last)
        site_counts = counts

        def counts(info):
            (a, p), b = site_counts(info[0]), info[1]
            return jnp.concatenate([a, b.accepted.sum()[None]]), jnp.concatenate([p, b.proposed.sum()[None]])

        def draw_counts(info):
            (a, p), b = _per_particle_counts(info[0]), info[1]
            return a + b.accepted[0], p + b.proposed[0]

        target = np.append(np.full(n_sites, target), TARGET_ACCEPT)  # the Laplace move's own target
    return kernel, algo, counts, draw_counts, target


def _stage(model, terms, s: PSLPSettings, patch_steps, key, pos, scales, active, data, tables, n_rest, thin):
    """Tune, run ``n_rest`` more sweeps, then record ``s.n_draws`` draws every ``thin`` sweeps.

    pos: (N, 2, P); scales: (N,), or (N + 1,) with Laplace moves (the last the Laplace HMC step size); active:
    (N,) float; n_rest, thin: traced ints (so every stage, intermediate or final, shares one compiled function).
    Returns the new position, scales, acceptance rates of the sampling phase (N,),
    a log density trace (mean over particles, per window/draw) and (the draws (n_draws, N, 2, P), the
    acceptance rate of every draw (n_draws, P): all moves over its ``thin`` sweeps; NaN when ``thin`` is 0).
    """
    kernel, algo, counts, draw_counts, target = _stage_kernel(
        model, terms, s, patch_steps, data, active, tables, pos.shape[0]
    )
    adapt = scale_adaptation(target=target, alpha=s.adapt_rate, delta=0.05)
    tuning = runner.Tuning(adapt, s.tune_windows, s.tune_window_sweeps, counts)
    res = runner.run(
        kernel,
        key,
        algo.init(pos),
        scales,
        n_draws=s.n_draws,
        thin=thin,
        burn_in=n_rest,
        tuning=tuning,
        counts=counts,
        extract=lambda st: (st.position, runner.mean_logdensity(st)),
        draw_counts=draw_counts,
    )
    draws, trace_draw = res.draws
    acc, prop = res.stats
    d_acc, d_prop = res.draw_stats  # (n_draws, P): every move type, every site, over the draw's thin sweeps
    draw_rate = jnp.where(d_prop > 0, d_acc / jnp.maximum(d_prop, 1.0), jnp.nan)
    trace = jnp.concatenate([res.tune_trace, res.burnin_trace, trace_draw])
    return res.state.position, res.params, acc / jnp.maximum(prop, 1.0), trace, (draws, draw_rate)


@functools.lru_cache(maxsize=32)
def _compiled_stage(model, terms, settings: PSLPSettings, patch_steps: int):
    """One jitted, trial-vmapped stage function per (model, terms, :func:`stage_key` settings, patch steps)."""
    fn = partial(_stage, model, terms, settings, patch_steps)
    return jax.jit(jax.vmap(fn, in_axes=(0, 0, 0, 0, 0, 0, None, None)))


def _per_particle_counts(info):
    """(accepted, proposed) per particle, pooled over move types and sites: the per-draw acceptance."""
    return info.accepted.sum((0, 1)), info.proposed.sum((0, 1))


def _nuts_stage(model, terms, n_warmup, n_draws, thin, key, pos, data, chain_method="sequential"):
    """Final all-data stage with blackjax NUTS, one particle chain after another.

    The box prior is sampled exactly through x = lo + (hi - lo) * sigmoid(z) with its
    log-Jacobian, so NUTS sees a smooth unconstrained density; coordinates that are
    fixed (beacons, the beacon-free frame) get a N(0, 1) dummy in z and stay put in x.
    Window adaptation (step size, diagonal mass matrix) runs on particle 0; every
    particle then starts from its own position with those parameters, its draws by ``mcmc.runner.draw``, the
    particles' chains by ``runner.map_chains`` (``chain_method`` "sequential" or "vmap").
    pos: (N, 2, P).  Returns draws (n_draws, N, 2, P) and (acceptance, divergences,
    mean integration steps) per particle.
    """
    lo, hi = data.lower, data.upper
    width = hi - lo
    free = (width > 0) & (data.coord_mask > 0)
    safe_w = jnp.where(free, width, 1.0)

    def to_x(z):
        return jnp.where(free, lo + safe_w * jax.nn.sigmoid(z), lo)

    def logp(z):
        ll = logdensity(model, data, to_x(z)[..., None], None, terms)[0]
        logj = jnp.where(free, jnp.log(safe_w) + jax.nn.log_sigmoid(z) + jax.nn.log_sigmoid(-z), -0.5 * z * z)
        return ll + jnp.sum(logj)

    u = jnp.clip((pos - lo[..., None]) / safe_w[..., None], 1e-5, 1 - 1e-5)
    z0 = jnp.where(free[..., None], jnp.log(u) - jnp.log1p(-u), 0.0)  # (N, 2, P)
    z0 = jnp.moveaxis(z0, -1, 0)  # (P, N, 2)
    k_warm, k_run = jax.random.split(key)
    warm = blackjax.window_adaptation(blackjax.nuts, logp)
    (_, params), _ = warm.run(k_warm, z0[0], num_steps=n_warmup)
    nuts = blackjax.nuts(logp, **params)

    kernel = lambda k, st, _: nuts.step(k, st)

    def one_chain(k, z):  # the runner's draws, a draw's thin steps keyed split(key, thin) (the NUTS chain's keys)
        res = runner.draw(
            kernel, k, nuts.init(z), None, n_draws, thin, _nuts_counts, lambda st: to_x(st.position), split_keys=True
        )
        acc, div, lf = res.stats
        n = n_draws * thin
        return res.draws, acc / n, div, lf / n

    # default chain by chain (lax.map, no vmap): a vmapped NUTS step waits for the longest trajectory
    keys = jax.random.split(k_run, z0.shape[0])
    xs, acc, div, lf = runner.map_chains(one_chain, keys, z0, chain_method=chain_method)
    return jnp.moveaxis(xs, 0, -1), (acc, div, lf, params["step_size"])


def _nuts_counts(info):
    """(acceptance rate, divergence, integration steps) of one NUTS step: what the NUTS stage sums."""
    return info.acceptance_rate, info.is_divergent.astype(jnp.int32), info.num_integration_steps


@functools.lru_cache(maxsize=8)
def _compiled_nuts(*static, chain_method="sequential"):
    f = partial(_nuts_stage, *static, chain_method=chain_method)
    # trials one after another too (lax.map): no lane waits for another trial's trajectories
    return jax.jit(lambda keys, pos, data: jax.lax.map(lambda a: f(*a), (keys, pos, data)))


def _select(mode, k, key, pos, active, fixed):
    """Add k non-localized sensors: lowest variance metric, or random ones."""
    mean = pos.mean(-1, keepdims=True)
    v = jnp.mean(jnp.sqrt(jnp.sum((pos - mean) ** 2, axis=1)), axis=-1)  # (N,)
    score = v if mode == "iterative" else jax.random.uniform(key, v.shape)
    score = jnp.where((active > 0) | fixed, jnp.inf, score)
    idx = jnp.argsort(score)[:k]
    add = jnp.zeros_like(active).at[idx].set(jnp.isfinite(score[idx]).astype(active.dtype))
    return jnp.maximum(active, add), v


@functools.lru_cache(maxsize=32)
def _compiled_select(mode, k):
    return jax.jit(jax.vmap(partial(_select, mode, k)))


def _stacked_classes(prepped, free, n):
    """(T, n_colours, width) colour classes of every trial's reading graph (its free sites), padded with n."""
    tables = [colour_classes(np.asarray(pp.data.nbr), f, n_sites=n) for pp, f in zip(prepped, free)]
    nc, w = max(t.shape[0] for t in tables), max(t.shape[1] for t in tables)
    return jnp.asarray(np.stack([pad_classes(t, nc, w, n) for t in tables]), jnp.int32)


def _stacked_patches(prepped, radius, n):
    """(T, N, M) patch tables (localization.proposals.patch_table), padded with n."""
    tables = [patch_table(np.asarray(pp.data.nbr), pp.fixed, radius) for pp in prepped]
    m = max(t.shape[1] for t in tables)
    return jnp.asarray(
        np.stack([np.pad(t, ((0, 0), (0, m - t.shape[1])), constant_values=n) for t in tables]), jnp.int32
    )


def _stacked_laplace(model, prepped, starts=None):
    """(S (T, 2N, F) float32, [precision kind] per trial): each trial's Laplace factor
    (localization.range.laplace) at its MAP point, ``starts``, or (None) at the MAP found from its truth."""
    out = []
    for t, pp in enumerate(prepped):
        x = starts[t] if starts is not None else refine_map(model, pp.data, pp.truth)[0]
        out.append(laplace_factor(pp.data, x, pp.fixed, model))
    return jnp.asarray(np.stack([o[0] for o in out]), jnp.float32), [o[1] for o in out]


def _stack(trees):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


@functools.lru_cache(maxsize=32)
def _compiled_draw_logdensity(model, terms):
    """The trial-vmapped full log density, one jitted function per (model, terms): a fresh ``jax.jit`` per run
    compiled it again for every run of the same shapes."""
    return jax.jit(jax.vmap(lambda xx, dd: logdensity(model, dd, xx, None, terms)))


def _draw_logdensity(model, terms, samples, data) -> np.ndarray:
    """Full log density (all readings) of every draw: samples (T, P, D, N, 2) -> (T, P, D)."""
    T, P, D, N, _ = samples.shape
    x = jnp.asarray(np.transpose(samples, (0, 3, 4, 1, 2)).reshape(T, N, 2, P * D), jnp.float32)
    f = _compiled_draw_logdensity(model, tuple(bool(t) for t in terms))
    return np.asarray(f(x, data), np.float64).reshape(T, P, D)
