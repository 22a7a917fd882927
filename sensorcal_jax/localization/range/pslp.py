"""Probabilistic sensor localization from ranges (thesis Ch.6): iterative multi-particle MCMC.

Algorithms (``PSLPSettings.algorithm``):

* ``"iterative"`` (§2.2): LocNodes starts as the beacons; every stage runs each
  particle's Metropolis chain using only the readings of pairs with at least one
  end in LocNodes, then adds the k non-localized sensors with the lowest
  variance metric (mean distance of the particles from their mean).  When every
  sensor is in LocNodes a final stage samples the full posterior.
* ``"random_order"`` (Fig. 6.2): the same, adding k sensors chosen at random.
* ``"standard"`` (§2.1): all readings from the first proposal, same budget.

Every particle is its own chain (M chains, vmapped in the trailing axis of the
single-site kernel); trials are stacked and ``jax.vmap``-ed, so a 50-trial
experiment is one compiled computation per stage kind, not 50 recompiles.
Proposal scales are per sensor, tuned at the start of every stage by
:func:`sensorcal_jax.mcmc.scale_adaptation` from the acceptance rate pooled over
the particles (Ch.7 §3.3), then frozen for the rest of the stage.  Besides the
thesis' Gaussian random walk, the proposal mixes rotations about and flips across
localized neighbours (``p_rotate``, ``p_reflect``) and trilateration jumps to the
intersections of two neighbours' measured circles (``p_trilat``), all exact
Metropolis-Hastings moves (``localization/range/proposals.py``); set the three to 0 for
the thesis' plain sampler.

Large sparse networks: ``sweep="coloured"`` updates the reading graph's colour classes one
vectorised step each (``mcmc.coloured``: the same exact Metropolis-within-Gibbs chain, class
by class); ``patch_moves`` adds rotations / reflections of whole BFS balls of sensors as block
Metropolis moves (``proposals.patch_sweep``); ``start="map"`` starts every particle at the
MDS-MAP + MAP point, ``start="truth"`` at the simulated truth (an oracle for diagnosis).

Beacon-free mode (``frame=(a, b, c)``): node a is fixed at the origin, b slides
on the positive x axis, c is kept in the upper half plane; the posterior is in
that frame.

What the data must give, and how a data set becomes the algorithm's terms: ``localization/range/prepare.py``.
"""

from __future__ import annotations

import functools
import math
import time
from functools import partial

import blackjax
import jax
import jax.numpy as jnp
import numpy as np

from ...io.ranges import RangeProblem, validate_range_data
from ...mcmc import runner
from ...mcmc.adaptation import scale_adaptation
from ...mcmc.coloured import colour_classes, coloured, pad_classes
from ...mcmc.sharding import shard_axis
from ...mcmc.single_site import SweepInfo, gaussian_site_proposal, single_site
from ...models.range import MeasurementModel, data_terms, local_delta, logdensity
from .initial_map import mds_map, refine_map
from .laplace import TARGET_ACCEPT, laplace_factor, laplace_kernel
from .posterior import RangePosterior
from .prepare import (
    check_anchoring,
    frame_transform,
    prepare_problem,
    unconnected_nodes,
)
from .proposals import patch_sweep, patch_table, ring_moves, ring_proposal
from .settings import PSLPSettings

__all__ = [
    "PSLPSettings",
    "prepare_problem",
    "localize",
    "localize_batch",
    "frame_transform",
    "check_anchoring",
    "unconnected_nodes",
]

# ---------------------------------------------------------------------------
# Jitted stage kernels (one trial; vmapped over trials by the caller)
# ---------------------------------------------------------------------------


def _stage(
    model,
    terms,
    order,
    p_rotate,
    p_reflect,
    p_trilat,
    sweep_kind,
    patch_steps,
    lap_moves,
    laplace_steps,
    n_tune_windows,
    window,
    n_draws,
    target,
    rate,
    key,
    pos,
    scales,
    active,
    data,
    sites,
    n_rest,
    thin,
):
    """Tune, run ``n_rest`` more sweeps, then record ``n_draws`` draws every ``thin`` sweeps.

    pos: (N, 2, P); scales: (N,), or (N + 1,) with ``lap_moves`` (the last the Laplace HMC step size); active: (N,) float;
    n_rest, thin: traced ints
    (so every stage, intermediate or final, shares one compiled function).
    Returns the new position, scales, acceptance rates of the sampling phase (N,),
    a log density trace (mean over particles, per window/draw) and (the draws (n_draws, N, 2, P), the
    acceptance rate of every draw (n_draws, P): all moves over its ``thin`` sweeps; NaN when ``thin`` is 0).
    """
    sites, classes, patches, laplace = sites  # free sites (S,); colour classes; patch table; Laplace factor S
    delta = lambda x, i, new: local_delta(model, data, x, i, new, active, terms)
    logd = lambda x: logdensity(model, data, x, active, terms)
    ring = (p_rotate + p_reflect + p_trilat) > 0
    if sweep_kind == "coloured":
        proposal = ring_moves(data, active, p_rotate, p_reflect, p_trilat, model) if ring else gaussian_site_proposal
        algo = coloured(delta, logd, order="shuffle" if order == "random" else "systematic", proposal=proposal)
        site_kernel = lambda k, st, sc: algo.step(k, st, sc[:, None], classes, data.coord_mask)
    else:
        proposal = ring_proposal(data, active, p_rotate, p_reflect, p_trilat, model) if ring else gaussian_site_proposal
        algo = single_site(delta, logd, order=order, proposal=proposal)
        site_kernel = lambda k, st, sc: algo.step(k, st, sc[:, None], sites, data.coord_mask)
    if patch_steps > 0:  # then patch_steps patch moves; their counts are move types n_moves, n_moves + 1
        patch = patch_sweep(model, data, patches, sites, patch_steps, active, terms)

        def kernel(k, st, sc):
            k1, k2 = jax.random.split(k)
            st, info = site_kernel(k1, st, sc)
            st, (pa, pp) = patch(k2, st)
            return st, SweepInfo(jnp.concatenate([info.accepted, pa]), jnp.concatenate([info.proposed, pp]))
    else:
        kernel = site_kernel
    # the random-walk move (type 0) drives the scale adaptation, pooled over particles
    counts = runner.acceptance_counts(move=0, pool_axes=-1)
    draw_counts = _per_particle_counts
    if lap_moves > 0:  # then lap_moves moves on the Laplace Gaussian (range_laplace), its step size the last scale
        lap = laplace_kernel(model, data, laplace, lap_moves, laplace_steps, active, terms)
        sweep_kernel, site_counts = kernel, counts

        def kernel(k, st, sc):
            k1, k2 = jax.random.split(k)
            st, info = sweep_kernel(k1, st, sc[:-1])
            st, binfo = lap(k2, st, sc[-1])
            return st, (info, binfo)

        def counts(info):
            (a, p), b = site_counts(info[0]), info[1]
            return jnp.concatenate([a, b.accepted.sum()[None]]), jnp.concatenate([p, b.proposed.sum()[None]])

        def all_counts(info):
            (a, p), b = _per_particle_counts(info[0]), info[1]
            return a + b.accepted[0], p + b.proposed[0]

        draw_counts = all_counts
        target = np.append(np.full(pos.shape[0], target), TARGET_ACCEPT)  # the Laplace move's own target
    tuning = runner.Tuning(scale_adaptation(target=target, alpha=rate, delta=0.05), n_tune_windows, window, counts)
    res = runner.run(
        kernel,
        key,
        algo.init(pos),
        scales,
        n_draws=n_draws,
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


def _per_particle_counts(info):
    """(accepted, proposed) per particle, pooled over move types and sites: the per-draw acceptance."""
    return info.accepted.sum((0, 1)), info.proposed.sum((0, 1))


def _nuts_stage(model, terms, n_warmup, n_draws, thin, key, pos, data):
    """Final all-data stage with blackjax NUTS, one particle chain after another.

    The box prior is sampled exactly through x = lo + (hi - lo) * sigmoid(z) with its
    log-Jacobian, so NUTS sees a smooth unconstrained density; coordinates that are
    fixed (beacons, the beacon-free frame) get a N(0, 1) dummy in z and stay put in x.
    Window adaptation (step size, diagonal mass matrix) runs on particle 0; every
    particle then starts from its own position with those parameters.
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

    def one_chain(args):
        k, z = args

        def draw(st, kk):
            def step(c, k3):
                st, acc, div, lf = c
                st, info = nuts.step(k3, st)
                return (st, acc + info.acceptance_rate, div + info.is_divergent, lf + info.num_integration_steps), None

            (st, acc, div, lf), _ = jax.lax.scan(step, (st, 0.0, 0, 0), jax.random.split(kk, thin))
            return st, (to_x(st.position), acc, div, lf)

        _, (xs, acc, div, lf) = jax.lax.scan(draw, nuts.init(z), jax.random.split(k, n_draws))
        n = n_draws * thin
        return xs, jnp.sum(acc) / n, jnp.sum(div), jnp.sum(lf) / n

    # chain by chain (lax.map, no vmap): a vmapped NUTS step waits for the longest trajectory
    xs, acc, div, lf = jax.lax.map(one_chain, (jax.random.split(k_run, z0.shape[0]), z0))
    return jnp.moveaxis(xs, 0, -1), (acc, div, lf, params["step_size"])


@functools.lru_cache(maxsize=8)
def _compiled_nuts(*static):
    f = partial(_nuts_stage, *static)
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
def _compiled_stage(*static):
    """One jitted, trial-vmapped stage function per static configuration (reused across calls)."""
    return jax.jit(jax.vmap(partial(_stage, *static), in_axes=(0, 0, 0, 0, 0, 0, None, None)))


@functools.lru_cache(maxsize=32)
def _compiled_select(mode, k):
    return jax.jit(jax.vmap(partial(_select, mode, k)))


# ---------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------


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


HMC_STEP0 = 0.2  # the Laplace HMC step size (whitened units) before tuning


def _stacked_laplace(model, prepped, starts=None):
    """(S (T, 2N, F) float32, [precision kind] per trial): each trial's Laplace factor
    (localization.range_laplace) at its MAP point, ``starts``, or (None) at the MAP found from its truth."""
    out = []
    for t, pp in enumerate(prepped):
        x = starts[t] if starts is not None else refine_map(model, pp.data, pp.truth)[0]
        out.append(laplace_factor(pp.data, x, pp.fixed, model))
    return jnp.asarray(np.stack([o[0] for o in out]), jnp.float32), [o[1] for o in out]


def _stack(trees):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


def localize_batch(
    problems,
    model: MeasurementModel | None = None,
    settings: PSLPSettings | None = None,
    seed: int = 0,
    progress: bool = True,
    record_stages: bool = True,
):
    """Localize several networks of the same size at once (trials vmapped).

    Returns a list of :class:`~sensorcal_jax.localization.posterior.RangePosterior`.
    """
    settings = settings or PSLPSettings()
    model = model or MeasurementModel()
    probs = [
        p if isinstance(p, RangeProblem) else validate_range_data(p, allow_no_anchors=settings.frame is not None)
        for p in problems
    ]
    if not probs:
        raise ValueError("localize_batch: no problems given")
    n = probs[0].n_nodes
    if any(p.n_nodes != n for p in probs):
        raise ValueError("localize_batch: all problems in a batch must have the same number of nodes")
    ln = model.log_readings
    prepped0 = [prepare_problem(p, settings, lognormal=ln) for p in probs]
    k_pad = max(int(pp.data.nbr.shape[1]) for pp in prepped0)
    kc_pad = max(int(pp.data.cnbr.shape[1]) for pp in prepped0)
    prepped = [prepare_problem(p, settings, k_pad=k_pad, lognormal=ln, kc_pad=kc_pad) for p in probs]
    flags = [data_terms(pp.data) for pp in prepped]
    terms = (any(f[0] for f in flags), any(f[1] for f in flags))
    free = [np.flatnonzero(~pp.fixed) for pp in prepped]
    if any(len(f) != len(free[0]) for f in free):
        raise ValueError("localize_batch: all problems in a batch must have the same number of fixed nodes")
    n_free = len(free[0])
    T, P = len(prepped), settings.n_particles
    data = _stack([pp.data for pp in prepped])
    sites = jnp.asarray(np.stack(free), jnp.int32)
    s = settings
    patch_steps = int(math.ceil(s.patch_moves * n_free)) if n_free else 0
    sites = (
        sites,
        _stacked_classes(prepped, free, n) if s.sweep == "coloured" else jnp.zeros((len(free), 1, 1), jnp.int32),
        _stacked_patches(prepped, s.patch_radius, n) if patch_steps else jnp.zeros((len(free), 1, 1), jnp.int32),
        None,
    )
    fixed = jnp.asarray(np.stack([pp.fixed for pp in prepped]))

    rng = np.random.default_rng(seed)
    key = jax.random.key(seed)
    lo = np.stack([pp.lower for pp in prepped])
    hi = np.stack([pp.upper for pp in prepped])
    u = rng.uniform(size=(T, n, 2, P))
    pos0 = lo[..., None] + u * (hi - lo)[..., None]
    pos0 = np.where(
        np.stack([pp.fixed for pp in prepped])[:, :, None, None],
        np.stack([pp.fixed_positions for pp in prepped])[..., None],
        pos0,
    )
    width = float(np.max(probs[0].area[1] - probs[0].area[0]))
    init_scale = settings.init_scale or width / 10.0
    if settings.start == "map":  # every particle at the network's MAP point (the sampler's tuning spreads them)
        starts = [
            refine_map(model, pp.data, mds_map(p, seed=seed + k)[0])[0] for k, (p, pp) in enumerate(zip(probs, prepped))
        ]
        pos0 = np.broadcast_to(np.stack(starts)[..., None], pos0.shape).copy()
        init_scale = settings.init_scale or 1.0
    elif settings.start == "truth":  # the oracle start: every particle at the simulated truth
        if any(pp.truth is None for pp in prepped):
            raise ValueError("start 'truth' needs the true positions (simulated data with 'positions')")
        pos0 = np.broadcast_to(np.stack([pp.truth for pp in prepped])[..., None], pos0.shape).copy()
        init_scale = settings.init_scale or 1.0
    lap_moves = int(s.laplace_moves)
    if lap_moves:  # the Laplace Gaussian at the MAP point (from the truth too: the oracle's sampler is the same)
        factors, lap_info = _stacked_laplace(model, prepped, starts if settings.start == "map" else None)
        sites = sites[:3] + (factors,)  # S per trial
    pos = jnp.asarray(pos0, jnp.float32)
    pos = shard_axis(pos, -1, size=P, what="the PSLP particles (n_particles)")  # several devices: particles split
    scales = jnp.full((T, n), init_scale, jnp.float32)
    if lap_moves:  # the HMC step size, tuned with the site scales
        scales = jnp.concatenate([scales, jnp.full((T, 1), HMC_STEP0, jnp.float32)], axis=1)

    s = settings
    if s.algorithm == "standard" or s.start in ("map", "truth"):
        active = jnp.ones((T, n), jnp.float32)
    else:
        active = jnp.asarray(np.stack([pp.initial_active for pp in prepped]), jnp.float32)
    n_to_add = int(n_free - (np.sum(prepped[0].initial_active) - np.sum(prepped[0].fixed)))
    n_stages = int(math.ceil(max(n_to_add, 0) / s.sensors_per_iteration))  # stages before all are in
    if s.start in (
        "map",
        "truth",
    ):  # every node starts at one global point: nothing to grow, straight to the final stage
        n_stages = 0
    tune_sweeps = s.tune_windows * s.tune_window_sweeps

    rest = (int(s.tune_windows), int(s.tune_window_sweeps), int(s.n_draws), float(s.target_accept), float(s.adapt_rate))
    kind = (s.sweep, patch_steps, lap_moves, int(s.laplace_steps))
    stage_fn = _compiled_stage(
        model, terms, s.order, float(s.p_rotate), float(s.p_reflect), float(s.p_trilat), *kind, *rest
    )
    final_fn = (
        stage_fn if s.final_moves == "ring" else _compiled_stage(model, terms, s.order, 0.0, 0.0, 0.0, *kind, *rest)
    )
    n_rest_stage = jnp.asarray(max(s.sweeps_per_stage - tune_sweeps, 0), jnp.int32)
    select_fn = _compiled_select(
        "iterative" if s.algorithm != "random_order" else "random_order", int(s.sensors_per_iteration)
    )

    history = []  # per stage: cumulative proposals per particle, mean positions...
    proposals = 0
    t0 = time.perf_counter()
    try:
        from tqdm.auto import tqdm  # deferred: the bar is optional (ImportError: none)

        bar = tqdm(total=n_stages + 1, desc=f"pslp[{s.algorithm}] x{T}", disable=not progress, leave=False)
    except ImportError:  # pragma: no cover
        bar = None
    traces = []
    accept = None
    kernel_info = None
    draw_acc = None  # (T, P, D) per-draw acceptance of the ring / random-walk final stage (NUTS: in kernel_info)
    try:
        for stage in range(n_stages):
            key, k1, k2 = jax.random.split(key, 3)
            pos, scales, accept, trace, _ = stage_fn(
                jax.random.split(k1, T), pos, scales, active, data, sites, n_rest_stage, jnp.asarray(0, jnp.int32)
            )
            proposals += (tune_sweeps + max(s.sweeps_per_stage - tune_sweeps, 0)) * n_free
            traces.append(np.asarray(trace))
            if record_stages:
                history.append(
                    {"proposals": proposals, "positions": np.asarray(pos), "n_active": np.asarray(active.sum(-1))}
                )
            if s.algorithm != "standard":
                active, _ = select_fn(jax.random.split(k2, T), pos, active, fixed)
            if bar is not None:
                bar.update(1)
        active = jnp.ones((T, n), jnp.float32)
        key, k1 = jax.random.split(key)
        if s.final_moves == "nuts":
            # the sensors added last have not moved yet: burn in with the ring sampler on all
            # data (final_sweeps), then NUTS from there
            pos, scales, accept, trace, _ = stage_fn(
                jax.random.split(k1, T),
                pos,
                scales,
                active,
                data,
                sites,
                jnp.asarray(s.final_sweeps, jnp.int32),
                jnp.asarray(0, jnp.int32),
            )
            proposals += (tune_sweeps + s.final_sweeps) * n_free
            traces.append(np.asarray(trace))
            k1 = jax.random.fold_in(k1, 1)
            nuts_fn = _compiled_nuts(model, terms, int(s.nuts_warmup), int(s.n_draws), int(s.nuts_thin))
            draws, (n_acc, n_div, n_lf, n_step) = nuts_fn(jax.random.split(k1, T), pos, data)
            draws = np.asarray(draws)
            pos = draws[:, -1]
            accept = np.repeat(np.asarray(n_acc).mean(-1, keepdims=True), n, axis=1)
            kernel_info = [
                dict(
                    kernel="nuts",
                    warmup_steps=int(s.nuts_warmup),
                    steps_per_particle=int(s.n_draws * s.nuts_thin),
                    acceptance=float(np.mean(n_acc[t])),
                    divergences=int(np.sum(n_div[t])),
                    mean_integration_steps=float(np.mean(n_lf[t])),
                    step_size=float(n_step[t]),
                )
                for t in range(T)
            ]
        else:
            pos, scales, accept, trace, (draws, draw_acc) = final_fn(
                jax.random.split(k1, T),
                pos,
                scales,
                active,
                data,
                sites,
                jnp.asarray(s.final_sweeps, jnp.int32),
                jnp.asarray(s.thin, jnp.int32),
            )
            if lap_moves:  # the last scale / rate are the Laplace move's
                sweeps = tune_sweeps + s.final_sweeps + s.n_draws * s.thin
                kernel_info = [
                    dict(
                        kernel="laplace_hmc",
                        moves_per_sweep=lap_moves,
                        moves=sweeps * lap_moves,
                        leapfrog_steps=int(s.laplace_steps),
                        step_size=float(scales[t, -1]),
                        acceptance=float(accept[t, -1]),
                        precision=lap_info[t],
                    )
                    for t in range(T)
                ]
                scales, accept = scales[:, :-1], accept[:, :-1]
            draws = np.asarray(draws)  # (T, D, N, 2, P)
            draw_acc = np.transpose(np.asarray(draw_acc, float), (0, 2, 1))  # (T, P, D)
            proposals += (tune_sweeps + s.final_sweeps + s.n_draws * s.thin) * n_free
            traces.append(np.asarray(trace))
        if record_stages:
            history.append({"proposals": proposals, "positions": np.asarray(pos), "n_active": np.full(T, n)})
        if bar is not None:
            bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    runtime = time.perf_counter() - t0
    out = []
    samples = np.transpose(draws, (0, 4, 1, 2, 3))  # (T, P, D, N, 2)
    lp = _draw_logdensity(model, terms, samples, data)  # (T, P, D)
    for t, pp in enumerate(prepped):
        hist = [
            {
                "proposals": h["proposals"],
                "positions": np.transpose(h["positions"][t], (2, 0, 1)),
                "n_active": int(h["n_active"][t]),
            }
            for h in history
        ]
        out.append(
            RangePosterior(
                samples=samples[t],
                problem=pp.problem,
                truth=pp.truth,
                fixed=pp.fixed,
                model=model,
                settings=s,
                n_proposals=int(proposals),
                runtime_s=runtime / T,
                stage_history=hist,
                trace=np.concatenate([tr[t] for tr in traces]) if traces else None,
                acceptance=np.asarray(accept[t]),
                scales=np.asarray(scales[t]),
                kernel_info=None if kernel_info is None else kernel_info[t],
                log_density=lp[t],
                unconnected=list(pp.unconnected or []),
                draw_acceptance=None if draw_acc is None else draw_acc[t],
            )
        )
    return out


def _draw_logdensity(model, terms, samples, data) -> np.ndarray:
    """Full log density (all readings) of every draw: samples (T, P, D, N, 2) -> (T, P, D)."""
    T, P, D, N, _ = samples.shape
    x = jnp.asarray(np.transpose(samples, (0, 3, 4, 1, 2)).reshape(T, N, 2, P * D), jnp.float32)
    f = jax.jit(jax.vmap(lambda xx, dd: logdensity(model, dd, xx, None, terms)))
    return np.asarray(f(x, data), np.float64).reshape(T, P, D)


def localize(
    problem,
    model: MeasurementModel | None = None,
    settings: PSLPSettings | None = None,
    seed: int = 0,
    progress: bool = True,
):
    """Localize one network; returns a :class:`RangePosterior`."""
    return localize_batch([problem], model, settings, seed, progress)[0]
