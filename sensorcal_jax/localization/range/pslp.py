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
The settings (frozen, validated): ``localization/range/settings.py``; the compiled stage programs, built from
the MCMC core's pieces (``mcmc.base.compose``, ``mcmc.runner``): ``localization/range/pslp_stage.py``; this module is
the driver (prepare the trials, start, grow LocNodes, the final stage, the posteriors).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ...io.ranges import RangeProblem, validate_range_data
from ...mcmc.sharding import shard_axis
from ...models.measurement import RANGE_KINDS
from ...models.range import MeasurementModel, data_terms
from .initial_map import mds_map, refine_map
from .posterior import RangePosterior, free_split_rhat
from .prepare import (
    check_anchoring,
    frame_transform,
    prepare_problem,
    unconnected_nodes,
)
from .pslp_stage import (
    HMC_STEP0,
    _compiled_nuts,
    _compiled_select,
    _compiled_stage,
    _draw_logdensity,
    _nuts_stage,
    _stack,
    _stacked_classes,
    _stacked_laplace,
    _stacked_patches,
    stage_key,
)
from .settings import ALGORITHMS, CHAIN_METHODS, FINAL_MOVES, SWEEPS, PSLPSettings

__all__ = [
    "PSLPSettings",
    "prepare_problem",
    "localize",
    "localize_batch",
    "frame_transform",
    "check_anchoring",
    "unconnected_nodes",
    "ALGORITHMS",
    "FINAL_MOVES",
    "SWEEPS",
    "CHAIN_METHODS",
    "_nuts_stage",
]


# ---------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------


class _Batch(NamedTuple):
    """The trials of one batch, prepared: what every stage reads."""

    probs: list
    prepped: list
    terms: tuple
    n: int  # nodes
    n_free: int
    data: object  # the stacked RangeData
    tables: tuple  # (free sites (T, S), colour classes, patch tables, Laplace factors or None)
    fixed: jax.Array  # (T, N) bool
    patch_steps: int
    lap_info: list | None  # per trial: the Laplace precision's kind


def _check_problems(problems, settings):
    probs = [
        p if isinstance(p, RangeProblem) else validate_range_data(p, allow_no_anchors=settings.frame is not None)
        for p in problems
    ]
    if not probs:
        raise ValueError("localize_batch: no problems given")
    n = probs[0].n_nodes
    if any(p.n_nodes != n for p in probs):
        raise ValueError("localize_batch: all problems in a batch must have the same number of nodes")
    return probs, n


def _prepare_batch(problems, model, s: PSLPSettings) -> _Batch:
    """Validate and prepare every trial, padded to one neighbour-table width, and stack them."""
    probs, n = _check_problems(problems, s)
    if model.kind not in RANGE_KINDS:
        raise ValueError(
            f"localize: measurement model {model.kind!r} reads dB, not distances; received signal strength is "
            "localized by localization.range.rss_localize.localize_rss (the channel sampled)"
        )
    ln = model.log_readings
    prepped0 = [prepare_problem(p, s, lognormal=ln) for p in probs]
    k_pad = max(int(pp.data.nbr.shape[1]) for pp in prepped0)
    kc_pad = max(int(pp.data.cnbr.shape[1]) for pp in prepped0)
    prepped = [prepare_problem(p, s, k_pad=k_pad, lognormal=ln, kc_pad=kc_pad) for p in probs]
    flags = [data_terms(pp.data) for pp in prepped]
    terms = (any(f[0] for f in flags), any(f[1] for f in flags))
    free = [np.flatnonzero(~pp.fixed) for pp in prepped]
    if any(len(f) != len(free[0]) for f in free):
        raise ValueError("localize_batch: all problems in a batch must have the same number of fixed nodes")
    n_free = len(free[0])
    patch_steps = int(math.ceil(s.patch_moves * n_free)) if n_free else 0
    empty = jnp.zeros((len(free), 1, 1), jnp.int32)
    tables = (
        jnp.asarray(np.stack(free), jnp.int32),
        _stacked_classes(prepped, free, n) if s.sweep == "coloured" else empty,
        _stacked_patches(prepped, s.patch_radius, n) if patch_steps else empty,
        None,
    )
    fixed = jnp.asarray(np.stack([pp.fixed for pp in prepped]))
    data = _stack([pp.data for pp in prepped])
    return _Batch(probs, prepped, terms, n, n_free, data, tables, fixed, patch_steps, None)


def _start(batch: _Batch, model, s: PSLPSettings, seed: int):
    """Particles' starting positions (T, N, 2, P) float32 (uniform in the prior box, or the MAP / true point),
    the initial scales (T, N) (+ the Laplace step size) and the batch with its Laplace factors."""
    probs, prepped, n = batch.probs, batch.prepped, batch.n
    T, P = len(prepped), s.n_particles
    rng = np.random.default_rng(seed)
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
    init_scale = s.init_scale or width / 10.0
    starts = None
    if s.start == "map":  # every particle at the network's MAP point (the sampler's tuning spreads them)
        starts = [
            refine_map(model, pp.data, mds_map(p, seed=seed + k)[0])[0] for k, (p, pp) in enumerate(zip(probs, prepped))
        ]
        pos0 = np.broadcast_to(np.stack(starts)[..., None], pos0.shape).copy()
        init_scale = s.init_scale or 1.0
    elif s.start == "truth":  # the oracle start: every particle at the simulated truth
        if any(pp.truth is None for pp in prepped):
            raise ValueError("start 'truth' needs the true positions (simulated data with 'positions')")
        pos0 = np.broadcast_to(np.stack([pp.truth for pp in prepped])[..., None], pos0.shape).copy()
        init_scale = s.init_scale or 1.0
    if s.laplace_moves:  # the Laplace Gaussian at the MAP point (from the truth too: the oracle's sampler is the same)
        factors, lap_info = _stacked_laplace(model, prepped, starts if s.start == "map" else None)
        batch = batch._replace(tables=batch.tables[:3] + (factors,), lap_info=lap_info)  # S per trial
    pos = jnp.asarray(pos0, jnp.float32)
    pos = shard_axis(pos, -1, size=P, what="the PSLP particles (n_particles)")  # several devices: particles split
    scales = jnp.full((T, n), init_scale, jnp.float32)
    if s.laplace_moves:  # the HMC step size, tuned with the site scales
        scales = jnp.concatenate([scales, jnp.full((T, 1), HMC_STEP0, jnp.float32)], axis=1)
    return pos, scales, batch


class _Progress:
    """What the stages accumulate: stage history, proposals per particle, log-density traces, the bar."""

    def __init__(self, s: PSLPSettings, T: int, n_stages: int, progress: bool, record_stages: bool):
        self.history, self.traces, self.proposals, self.record = [], [], 0, record_stages
        try:
            from tqdm.auto import tqdm  # deferred: the bar is optional (ImportError: none)

            self.bar = tqdm(total=n_stages + 1, desc=f"pslp[{s.algorithm}] x{T}", disable=not progress, leave=False)
        except ImportError:  # pragma: no cover
            self.bar = None

    def stage(self, n_proposals, trace, pos=None, n_active=None):
        self.proposals += n_proposals
        if trace is not None:
            self.traces.append(np.asarray(trace))
        if self.record and pos is not None:
            self.history.append({"proposals": self.proposals, "positions": np.asarray(pos), "n_active": n_active})

    def tick(self):
        if self.bar is not None:
            self.bar.update(1)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _n_stages(batch: _Batch, s: PSLPSettings) -> int:
    """Stages before every sensor is in LocNodes (none from a global MAP / true start: nothing to grow)."""
    if s.start in ("map", "truth"):
        return 0
    pp0 = batch.prepped[0]
    n_to_add = int(batch.n_free - (np.sum(pp0.initial_active) - np.sum(pp0.fixed)))
    return int(math.ceil(max(n_to_add, 0) / s.sensors_per_iteration))


def _grow(batch: _Batch, model, s: PSLPSettings, key, pos, scales, prog: _Progress):
    """The iterative stages: sample with the active readings, then add k sensors to LocNodes."""
    T, n = len(batch.prepped), batch.n
    if s.algorithm == "standard" or s.start in ("map", "truth"):
        active = jnp.ones((T, n), jnp.float32)
    else:
        active = jnp.asarray(np.stack([pp.initial_active for pp in batch.prepped]), jnp.float32)
    stage_fn = _compiled_stage(model, batch.terms, stage_key(s), batch.patch_steps)
    select_fn = _compiled_select(
        "iterative" if s.algorithm != "random_order" else "random_order", int(s.sensors_per_iteration)
    )
    tune_sweeps = s.tune_windows * s.tune_window_sweeps
    n_rest = jnp.asarray(max(s.sweeps_per_stage - tune_sweeps, 0), jnp.int32)
    accept = None
    for _ in range(_n_stages(batch, s)):
        key, k1, k2 = jax.random.split(key, 3)
        args = (active, batch.data, batch.tables, n_rest, jnp.asarray(0, jnp.int32))
        pos, scales, accept, trace, _ = stage_fn(jax.random.split(k1, T), pos, scales, *args)
        n_prop = (tune_sweeps + max(s.sweeps_per_stage - tune_sweeps, 0)) * batch.n_free
        prog.stage(n_prop, trace, pos, np.asarray(active.sum(-1)))
        if s.algorithm != "standard":
            active, _ = select_fn(jax.random.split(k2, T), pos, active, batch.fixed)
        prog.tick()
    return key, pos, scales, accept


def _final_nuts(batch: _Batch, model, s: PSLPSettings, k1, pos, scales, prog: _Progress):
    """The sensors added last have not moved yet: burn in with the ring sampler on all data (final_sweeps),
    then NUTS from there."""
    T, n = len(batch.prepped), batch.n
    active = jnp.ones((T, n), jnp.float32)
    stage_fn = _compiled_stage(model, batch.terms, stage_key(s), batch.patch_steps)
    args = (active, batch.data, batch.tables, jnp.asarray(s.final_sweeps, jnp.int32), jnp.asarray(0, jnp.int32))
    pos, scales, accept, trace, _ = stage_fn(jax.random.split(k1, T), pos, scales, *args)
    prog.stage((s.tune_windows * s.tune_window_sweeps + s.final_sweeps) * batch.n_free, trace)
    k1 = jax.random.fold_in(k1, 1)
    nuts_fn = _compiled_nuts(
        model, batch.terms, int(s.nuts_warmup), int(s.n_draws), int(s.nuts_thin), chain_method=s.nuts_chain_method
    )
    draws, (n_acc, n_div, n_lf, n_step) = nuts_fn(jax.random.split(k1, T), pos, batch.data)
    draws = np.asarray(draws)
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
    return draws, draws[:, -1], scales, accept, kernel_info, None


def _final_mcmc(batch: _Batch, model, s: PSLPSettings, k1, pos, scales, prog: _Progress):
    """The all-data stage of the ring (or random-walk) sampler, with its draws."""
    T, n = len(batch.prepped), batch.n
    active = jnp.ones((T, n), jnp.float32)
    final_fn = _compiled_stage(model, batch.terms, stage_key(s, ring=s.final_moves == "ring"), batch.patch_steps)
    args = (active, batch.data, batch.tables, jnp.asarray(s.final_sweeps, jnp.int32), jnp.asarray(s.thin, jnp.int32))
    pos, scales, accept, trace, (draws, draw_acc) = final_fn(jax.random.split(k1, T), pos, scales, *args)
    sweeps = s.tune_windows * s.tune_window_sweeps + s.final_sweeps + s.n_draws * s.thin
    prog.stage(sweeps * batch.n_free, trace)
    draws, draw_acc = np.asarray(draws), np.asarray(draw_acc)
    if s.final_rhat is not None:  # more chunks of the same compiled stage until the particles agree
        more = _until_mixed(batch, s, final_fn, k1, pos, scales, accept, draws, draw_acc, prog)
        pos, scales, accept, draws, draw_acc, chunk_sweeps = more
        sweeps += chunk_sweeps
    kernel_info = None
    if s.laplace_moves:  # the last scale / rate are the Laplace move's
        kernel_info = [
            dict(
                kernel="laplace_hmc",
                moves_per_sweep=int(s.laplace_moves),
                moves=sweeps * int(s.laplace_moves),
                leapfrog_steps=int(s.laplace_steps),
                step_size=float(scales[t, -1]),
                acceptance=float(accept[t, -1]),
                precision=batch.lap_info[t],
            )
            for t in range(T)
        ]
        scales, accept = scales[:, :-1], accept[:, :-1]
    draw_acc = np.transpose(np.asarray(draw_acc, float), (0, 2, 1))  # (T, P, D)
    return draws, pos, scales, accept, kernel_info, draw_acc


def _max_rhat(batch: _Batch, draws) -> float:
    """The largest split R-hat across the particles over every trial's free coordinates; draws (T, D, N, 2, P)."""
    fixed = np.asarray(batch.fixed)
    x = np.transpose(draws, (0, 4, 1, 2, 3))  # (T, P, D, N, 2), as the posteriors' samples
    return max(float(np.max(free_split_rhat(x[t], fixed[t]))) for t in range(x.shape[0]))


def _until_mixed(batch: _Batch, s: PSLPSettings, final_fn, k1, pos, scales, accept, draws, draw_acc, prog: _Progress):
    """``final_rhat``: chunks of the final stage's compiled program (its tuning windows, then ``n_draws`` draws
    every ``thin`` sweeps; no further burn-in), chunk ``c`` keyed ``fold_in(k1, c)``, until the largest split
    R-hat across the particles over all draws so far is at most ``s.final_rhat`` or ``s.final_max_chunks``
    chunks (the first included) are drawn; the caller's summary reports the R-hat either way (the driver warns).
    Returns pos, scales, the last chunk's acceptance, every draw, every draw's acceptance, the sweeps added."""
    T, n = len(batch.prepped), batch.n
    active = jnp.ones((T, n), jnp.float32)
    args = (active, batch.data, batch.tables, jnp.asarray(0, jnp.int32), jnp.asarray(s.thin, jnp.int32))
    parts, accs, added = [draws], [draw_acc], 0
    chunk = s.tune_windows * s.tune_window_sweeps + s.n_draws * s.thin
    while len(parts) < s.final_max_chunks and _max_rhat(batch, np.concatenate(parts, axis=1)) > s.final_rhat:
        key = jax.random.split(jax.random.fold_in(k1, len(parts)), T)
        pos, scales, accept, trace, (d, a) = final_fn(key, pos, scales, *args)
        parts.append(np.asarray(d))
        accs.append(np.asarray(a))
        prog.stage(chunk * batch.n_free, trace)
        added += chunk
    return pos, scales, accept, np.concatenate(parts, axis=1), np.concatenate(accs, axis=1), added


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
    s = settings or PSLPSettings()
    model = model or MeasurementModel()
    batch = _prepare_batch(problems, model, s)
    key = jax.random.key(seed)
    pos, scales, batch = _start(batch, model, s, seed)
    T, n = len(batch.prepped), batch.n
    prog = _Progress(s, T, _n_stages(batch, s), progress, record_stages)
    t0 = time.perf_counter()
    try:
        key, pos, scales, accept = _grow(batch, model, s, key, pos, scales, prog)
        key, k1 = jax.random.split(key)
        final = _final_nuts if s.final_moves == "nuts" else _final_mcmc
        draws, pos, scales, accept, kernel_info, draw_acc = final(batch, model, s, k1, pos, scales, prog)
        if record_stages:
            prog.history.append({"proposals": prog.proposals, "positions": np.asarray(pos), "n_active": np.full(T, n)})
        prog.tick()
    finally:
        prog.close()
    runtime = time.perf_counter() - t0
    return _posteriors(batch, model, s, draws, accept, scales, kernel_info, draw_acc, prog, runtime)


def _posteriors(batch: _Batch, model, s, draws, accept, scales, kernel_info, draw_acc, prog, runtime):
    """One RangePosterior per trial."""
    T = len(batch.prepped)
    samples = np.transpose(draws, (0, 4, 1, 2, 3))  # (T, P, D, N, 2)
    lp = _draw_logdensity(model, batch.terms, samples, batch.data)  # (T, P, D)
    out = []
    for t, pp in enumerate(batch.prepped):
        hist = [
            {
                "proposals": h["proposals"],
                "positions": np.transpose(h["positions"][t], (2, 0, 1)),
                "n_active": int(h["n_active"][t]),
            }
            for h in prog.history
        ]
        out.append(
            RangePosterior(
                samples=samples[t],
                problem=pp.problem,
                truth=pp.truth,
                fixed=pp.fixed,
                model=model,
                settings=s,
                n_proposals=int(prog.proposals),
                runtime_s=runtime / T,
                stage_history=hist,
                trace=np.concatenate([tr[t] for tr in prog.traces]) if prog.traces else None,
                acceptance=np.asarray(accept[t]),
                scales=np.asarray(scales[t]),
                kernel_info=None if kernel_info is None else kernel_info[t],
                log_density=lp[t],
                unconnected=list(pp.unconnected or []),
                draw_acceptance=None if draw_acc is None else draw_acc[t],
            )
        )
    return out


def localize(
    problem,
    model: MeasurementModel | None = None,
    settings: PSLPSettings | None = None,
    seed: int = 0,
    progress: bool = True,
):
    """Localize one network; returns a :class:`RangePosterior`."""
    return localize_batch([problem], model, settings, seed, progress)[0]
