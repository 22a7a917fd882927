"""The samplers of ``experiments.bench_pslp``, each set up and tuned by one function.

Each returns a ``Sampler``: its sampling phase as a generator (one interleaved
segment per ``next``) and ``finish()``, its results once the phase has run.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


def _compile(fn, *args):
    """AOT-compile ``jax.jit(fn)`` for these arguments; returns (compiled, seconds)."""
    import jax

    t0 = time.perf_counter()
    c = jax.jit(fn).lower(*args).compile()
    return c, time.perf_counter() - t0


def _robust(chunk_times):
    """Load-robust sampling time: median chunk time x number of chunks."""
    t = np.asarray(chunk_times, float)
    return float(np.median(t) * t.size)


def _segments(n, k):
    """Split range(n) into k contiguous, nearly equal segments (some may be empty)."""
    return [list(s) for s in np.array_split(np.arange(n), k)]


def _ess_stats(draws_cdk, seconds):
    """draws (chain, draw, 80) -> min/median ESS, min ESS/s, max split R-hat."""
    from sensorcal_jax.mcmc.diagnostics import ess, split_rhat

    x = np.asarray(draws_cdk, np.float64)
    e = np.asarray(ess(x, "bulk"))
    r = np.asarray(split_rhat(x))
    return {
        "draws_per_chain": int(x.shape[1]),
        "chains": int(x.shape[0]),
        "min_ess": float(e.min()),
        "median_ess": float(np.median(e)),
        "min_ess_per_s": float(e.min() / seconds),
        "max_split_rhat": float(np.nanmax(r)),
        "worst_coord": int(np.argmin(e)),
    }


def _rmse(est_free, truth_free):
    """Per-sensor 2-D RMSE: sqrt(mean_i ||x_i - x_i*||^2) (the CRLB's sqrt(trace / n))."""
    return float(np.sqrt(np.mean(np.sum((np.asarray(est_free) - truth_free) ** 2, axis=-1))))


def _timing(ct) -> dict:
    return {"sample_s": float(np.sum(ct)), "sample_s_robust": _robust(ct)}


def _draw_stats(P, r, cdk, with_rmse=True):
    """ESS / R-hat of (chain, draw, 80) draws over r's sampling time, posterior mean and sd (added to r)."""
    r.update(_ess_stats(cdk, r["sample_s"]))
    r["mean_free"] = cdk.reshape(-1, P.nf, 2).mean(0)
    r["sd_free"] = cdk.reshape(-1, P.dim).std(0)
    if with_rmse:
        r["posterior_mean_rmse"] = _rmse(r["mean_free"], P.truth_free)
    return r


@dataclass
class Sampler:
    """A sampler set up and tuned: ``phase`` runs its sampling phase one segment per ``next``;
    ``finish()`` (after the phase) returns its results; ``rec`` holds what the phase recorded."""

    name: str
    phase: Iterator
    finish: Callable[[], dict]
    rec: dict = field(default_factory=dict)


def _phase(n_chunks, K, state, chunk, rec):
    """Run ``state, out = chunk(w, state)`` for w < n_chunks in K segments (yield after each), each call
    timed to ``block_until_ready``; records chunk_times / outs / final state in ``rec``."""
    import jax

    ct, outs = [], []
    for seg in _segments(n_chunks, K):
        for w in seg:
            t1 = time.perf_counter()
            state, out = jax.block_until_ready(chunk(w, state))
            ct.append(time.perf_counter() - t1)
            outs.append(out)
        yield
    rec.update(chunk_times=ct, outs=outs, final=state)


# ---------------------------------------------------------------------------
# the posterior
# ---------------------------------------------------------------------------


def posterior(seed, cfg, log) -> SimpleNamespace:
    """The Fig. 6.3 network, its box-free density, the common starting points and the samplers' keys."""
    import jax
    import jax.numpy as jnp

    from sensorcal_jax.io.ranges import validate_range_data
    from sensorcal_jax.localization.range.pslp import PSLPSettings, prepare_problem
    from sensorcal_jax.mcmc.adaptation import scale_adaptation
    from sensorcal_jax.models.range import MeasurementModel, build_range_data, data_terms, observation_weights
    from sensorcal_jax.sim.range_network import simulate_range_network

    C = cfg["n_chains"]
    prob = validate_range_data(
        simulate_range_network(seed, n_sensors=40, n_beacons=4, sensing_range=None, directional=True)
    )
    settings = PSLPSettings()
    pp = prepare_problem(prob, settings)
    free = np.flatnonzero(~pp.fixed)
    truth = np.asarray(pp.truth, float)
    # the density every compared sampler uses: the free nodes' box widened to [-1e4, 1e4] (box removed)
    lo_w = np.where(pp.fixed[:, None], pp.lower, -1e4)
    hi_w = np.where(pp.fixed[:, None], pp.upper, 1e4)
    data = build_range_data(prob.ranges, pp.fixed, lo_w, hi_w, directional=prob.directional, coord_mask=pp.coord_mask)
    # common starting points: truth + N(0, init_noise^2) per sensor coordinate
    rng = np.random.default_rng(seed + 1)
    X0 = np.repeat(truth[None], C, axis=0)  # (C, N, 2)
    X0[:, free] += cfg["init_noise"] * rng.standard_normal((C, free.size, 2))
    X0[:, free] = np.clip(X0[:, free], prob.area[0] + 1e-3, prob.area[1] - 1e-3)
    k_a, k_ring, k_rmh, k_nuts = jax.random.split(jax.random.key(seed), 4)
    adapt = scale_adaptation(target=settings.target_accept, alpha=settings.adapt_rate, delta=0.05)
    P = SimpleNamespace(
        cfg=cfg,
        seed=seed,
        C=C,
        K=cfg["segments"],
        B=cfg["tune_window_sweeps"],
        prob=prob,
        pp=pp,
        settings=settings,
        model=MeasurementModel("gaussian_sqrt"),
        data=data,
        data_box=pp.data,
        terms=data_terms(pp.data),
        n=prob.n_nodes,
        free=free,
        nf=free.size,
        dim=2 * free.size,
        truth=truth,
        truth_free=truth[free],
        width=float(np.max(prob.area[1] - prob.area[0])),
        lo_w=lo_w,
        hi_w=hi_w,
        X0=X0,
        z0=X0[:, free].reshape(C, 2 * free.size),
        sites=jnp.asarray(free, jnp.int32),
        k_a=k_a,
        k_ring=k_ring,
        k_rmh=k_rmh,
        k_nuts=k_nuts,
        adapt=adapt,
        adapt_update=jax.jit(adapt.update),
    )
    log(
        f"posterior: N={P.n} nodes ({P.nf} free), {int(np.sum(observation_weights(prob.ranges, True)))} readings, "
        f"terms(censored, negative)={P.terms}, chains={C}, mode={cfg['mode']}"
    )
    return P


def logdens_fn(P):
    """The box-free log density of the 80 free coordinates (beacons at their known positions)."""
    import jax.numpy as jnp

    from sensorcal_jax.models.range import logdensity

    base, free_j = jnp.asarray(P.truth, jnp.float32), jnp.asarray(P.free)

    def logdens(z):
        return logdensity(P.model, P.data, base.at[free_j].set(z.reshape(P.nf, 2)), None, P.terms)

    return logdens


# ---------------------------------------------------------------------------
# (a) ours: single-site kernel, chains in the trailing axis
# ---------------------------------------------------------------------------


def _ours_block(P, proposal, dat):
    """One compiled-to-be block of B sweeps (recording every sweep); tuning, burn-in and sampling call it."""
    import jax
    import jax.numpy as jnp

    from sensorcal_jax.mcmc.single_site import build_sweep
    from sensorcal_jax.models.range import local_delta

    sweep = build_sweep(
        lambda x, i, new: local_delta(P.model, dat, x, i, new, None, P.terms), order=P.cfg["order"], proposal=proposal
    )

    def block(key, st, scales):
        def body(carry, k):
            st, acc, prop = carry
            st, info = sweep(k, st, scales[:, None], P.sites, dat.coord_mask)
            return (st, acc + info.accepted.sum(-1), prop + info.proposed.sum(-1)), st.position[P.sites]

        z = jnp.zeros((proposal.n_moves, P.n), jnp.float32)
        (st, acc, prop), draws = jax.lax.scan(body, (st, z, z), jax.random.split(key, P.B))
        return st, acc, prop, draws  # draws (B, nf, 2, C)

    return block


def ours_variants(P):
    """(name, proposal, data, key, label) of ours_rw, ours_ring and (full mode) ours_rw_box."""
    import jax

    from sensorcal_jax.localization.range.proposals import ring_proposal
    from sensorcal_jax.mcmc.single_site import gaussian_site_proposal

    v = [
        ("ours_rw", gaussian_site_proposal, P.data, P.k_a, "Gaussian random walk"),
        (
            "ours_ring",
            ring_proposal(P.data, None, 0.1, 0.1, 0.1, P.model),
            P.data,
            P.k_ring,
            "ring mixture (p_rot=p_ref=p_tri=0.1, the PSLP default)",
        ),
        (
            "ours_rw_box",
            gaussian_site_proposal,
            P.data_box,
            jax.random.fold_in(P.k_a, 7),
            "Gaussian random walk, library box prior [0, area]^2 (reference, different posterior)",
        ),
    ]
    return v if P.cfg["box_variant"] else v[:2]


def ours(P, name, proposal, dat, key, label, log) -> Sampler:
    """Compile, tune the per-sensor scales (random-walk acceptance pooled over chains), burn in."""
    import jax
    import jax.numpy as jnp

    from sensorcal_jax.mcmc.single_site import SingleSiteState
    from sensorcal_jax.models.range import logdensity

    cfg, B = P.cfg, P.B
    pos0 = jnp.asarray(np.transpose(P.X0, (1, 2, 0)), jnp.float32)  # (N, 2, C)
    st = SingleSiteState(pos0, jax.jit(lambda p, d: logdensity(P.model, d, p, None, P.terms))(pos0, dat))
    n_tune, n_burn, n_samp = cfg["tune_windows"], cfg["burn_sweeps"] // B, cfg["sweeps"] // B
    keys = list(jax.random.split(key, n_tune + n_burn + n_samp + 1))
    ad = P.adapt.init(jnp.full((P.n,), P.width / 10.0, jnp.float32))
    block_c, t_c = _compile(_ours_block(P, proposal, dat), keys[0], st, ad.scale)
    jax.block_until_ready(P.adapt_update(ad, jnp.zeros(P.n), jnp.ones(P.n)))  # compile the (tiny) update
    t0 = time.perf_counter()
    for w in range(n_tune):
        st, acc, prop, _ = block_c(keys[w], st, ad.scale)
        ad = P.adapt_update(ad, acc[0], prop[0])
    scales = ad.scale
    for w in range(n_burn):
        st, _, _, _ = block_c(keys[n_tune + w], st, scales)
    jax.block_until_ready(st)
    t_tune = time.perf_counter() - t0
    log(f"{name}: compiled in {t_c:.1f}s, tuned + burned in {t_tune:.2f}s")
    samp_keys = keys[n_tune + n_burn :]
    rec = dict(block_c=block_c, st=st, scales=scales)

    def chunk(w, s):
        s, acc, prop, d = block_c(samp_keys[w], s, scales)
        return s, (acc, prop, d)

    def finish():
        acc = sum(np.asarray(a, np.float64) for a, _, _ in rec["outs"])
        prop = sum(np.asarray(p, np.float64) for _, p, _ in rec["outs"])
        draws = np.concatenate([np.asarray(d) for _, _, d in rec["outs"]])  # (D, nf, 2, C)
        cdk = np.transpose(draws, (3, 0, 1, 2)).reshape(P.C, draws.shape[0], P.dim)
        n_prop, sc = float(prop.sum()), np.asarray(scales)[P.free]
        r = {
            "what": f"JAX single-site MH, {label}, {cfg['order']} scan, {P.C} chains in the trailing axis, "
            f"compiled blocks of {B} sweeps (lax.scan)",
            "compile_s": t_c,
            "tune_s": t_tune,
            "tune_sweeps": (n_tune + n_burn) * B,
            **_timing(rec["chunk_times"]),
            "sweeps": draws.shape[0],
            "proposals": n_prop,
        }
        r.update(
            proposals_per_s=n_prop / r["sample_s"],
            proposals_per_s_robust=n_prop / r["sample_s_robust"],
            acceptance=float(acc.sum() / max(n_prop, 1)),
            acceptance_per_move=[float(a) for a in acc.sum(-1) / np.maximum(prop.sum(-1), 1)],
            proposals_per_move=[float(p) for p in prop.sum(-1)],
            scales={"min": float(sc.min()), "median": float(np.median(sc)), "max": float(sc.max())},
        )
        _draw_stats(P, r, cdk)
        r["ess_per_sweep_min"] = r["min_ess"] / r["sweeps"]
        log(
            f"{name}: sample {r['sample_s']:.2f}s ({r['sweeps']} sweeps), {r['proposals_per_s']:.3g} prop/s, "
            f"min ESS {r['min_ess']:.0f} -> {r['min_ess_per_s']:.3g}/s, acc {r['acceptance']:.2f}"
        )
        return r

    return Sampler(name, _phase(n_samp, P.K, st, chunk, rec), finish, rec)


# ---------------------------------------------------------------------------
# (b) the plain NumPy reference kernel, one chain at a time, from ours' tuned states
# ---------------------------------------------------------------------------


def numpy_reference(P, name, src: Sampler, p_rot, p_ref, p_tri, seconds) -> Sampler:
    """Sweeps of every chain in turn until each segment's share of the time budget is spent."""
    from sensorcal_jax.localization.range.reference import NumpyRangeKernel

    kern = NumpyRangeKernel(
        P.model,
        P.prob.ranges,
        P.lo_w,
        P.hi_w,
        directional=P.prob.directional,
        p_rotate=p_rot,
        p_reflect=p_ref,
        p_trilat=p_tri,
        coord_mask=P.pp.coord_mask,
    )
    rec = dict(chunk_times=[], proposals=0, accepted=0)

    def phase():
        nrng = np.random.default_rng(P.seed + 2)
        X = [np.asarray(v, float).copy() for v in np.transpose(np.asarray(src.rec["st"].position), (2, 0, 1))]
        sc = np.asarray(src.rec["scales"], float)
        ct = rec["chunk_times"]
        for _ in range(P.K):
            spent = 0.0
            while spent < seconds / P.K:
                t1 = time.perf_counter()
                for c in range(P.C):  # one sweep of every chain
                    site = P.free if P.cfg["order"] == "systematic" else nrng.choice(P.free, P.nf)
                    noise = nrng.standard_normal((P.nf, 2))
                    aux = nrng.uniform(size=(P.nf, 4))  # always 4 uniforms
                    log_u = np.log(nrng.uniform(1e-38, 1.0, size=P.nf))
                    X[c], acc, prop = kern.sweep(X[c], site, noise, aux, log_u, sc)
                    rec["proposals"] += int(prop.sum())
                    rec["accepted"] += int(acc.sum())
                ct.append(time.perf_counter() - t1)
                spent += ct[-1]
            yield

    def finish():
        ct, n_prop = rec["chunk_times"], rec["proposals"]
        r = {
            "what": f"NumPy NumpyRangeKernel.sweep ({'ring mixture' if p_rot else 'Gaussian random walk'}), one "
            f"chain at a time, looped over {P.C} chains, same posterior / scales as {src.name}",
            **_timing(ct),
            "sweeps_per_chain": len(ct),
            "proposals": n_prop,
        }
        r.update(
            proposals_per_s=n_prop / r["sample_s"],
            proposals_per_s_robust=n_prop / r["sample_s_robust"],
            acceptance=rec["accepted"] / max(n_prop, 1),
        )
        return r

    return Sampler(name, phase(), finish, rec)


# ---------------------------------------------------------------------------
# (c) blackjax RMH on the joint 80-d density, chains vmapped
# ---------------------------------------------------------------------------


def _rmh_loop(chunk_c, states, sigma, keys, steps_per_chunk):
    """Chunks in turn from ``states``; returns the last states, acceptance per chain, draws (C, D, 80)."""
    import jax

    outs = []
    for k in keys:
        states, acc, d = chunk_c(k, states, sigma)
        outs.append((acc, d))
    outs = jax.block_until_ready(outs)
    acc = sum(np.asarray(a, np.float64) for a, _ in outs) / (len(outs) * steps_per_chunk)
    return states, acc, np.swapaxes(np.concatenate([np.asarray(d) for _, d in outs]), 0, 1)


def _rmh_grid(P, chunk_c, states, base_sigma, sd_pilot, key, log):
    """Short runs from the burned-in states for each step factor f, scored by jump distance per second."""
    import jax

    cfg, grid = P.cfg, []
    steps_per_chunk = cfg["rmh_chunk_draws"] * cfg["rmh_thin"]
    for f in cfg["rmh_grid"]:
        t0 = time.perf_counter()
        _, acc, dr = _rmh_loop(
            chunk_c,
            states,
            f * base_sigma,
            list(jax.random.split(key, cfg["rmh_grid_steps"] // steps_per_chunk)),
            steps_per_chunk,
        )
        ts = time.perf_counter() - t0
        # squared jump between consecutive (thinned) draws in posterior-sd units, averaged over coordinates;
        # the short runs are far shorter than RMH's autocorrelation time, so their ESS is noise, while the
        # jump distance is a stable proxy (for RWM every component diffuses at the same rate h * acc(h))
        esjd = float(np.mean(np.diff(dr, axis=1) ** 2 / sd_pilot**2))
        grid.append(
            {
                "factor": f,
                "esjd_per_s": esjd * dr.shape[1] / ts,
                "min_ess_per_s_short_run": _ess_stats(dr, ts)["min_ess_per_s"],
                "acceptance": float(np.mean(acc)),
                "sample_s": ts,
                "steps": cfg["rmh_grid_steps"],
            }
        )
        log(f"  rmh grid f={f}: acc {grid[-1]['acceptance']:.2f}, ESJD/s {grid[-1]['esjd_per_s']:.3g}")
    return grid


def rmh(P, src: Sampler, log) -> Sampler:
    """Pilot sd from ours_rw (charged to RMH's tuning), burn-in, step factor by ESJD/s, then sampling."""
    import blackjax
    import jax
    import jax.numpy as jnp

    cfg, C = P.cfg, P.C
    t0 = time.perf_counter()
    st, pil = src.rec["st"], []
    for w in range(max(cfg["rmh_pilot_sweeps"] // P.B, 1)):
        st, _, _, d = src.rec["block_c"](jax.random.fold_in(P.k_rmh, w), st, src.rec["scales"])
        pil.append(d)
    pil = np.concatenate([np.asarray(d) for d in jax.block_until_ready(pil)])  # (D, nf, 2, C)
    sd_pilot = np.transpose(pil, (3, 0, 1, 2)).reshape(-1, P.dim).std(0)
    t_pilot = time.perf_counter() - t0
    RB, thin = cfg["rmh_chunk_draws"], cfg["rmh_thin"]
    logdens = logdens_fn(P)

    def rmh_chunk(key, states, sigma):
        """RB draws, each after `thin` RMH steps of all chains (sigma is an argument: one compile)."""
        kernel = blackjax.normal_random_walk(logdens, sigma)

        def inner(c, k):
            s, acc = c
            s, info = jax.vmap(kernel.step)(jax.random.split(k, C), s)
            return (s, acc + info.is_accepted.astype(jnp.float32)), None

        def outer(c, k):
            c, _ = jax.lax.scan(inner, c, jax.random.split(k, thin))
            return c, c[0].position

        (s, acc), draws = jax.lax.scan(outer, (states, jnp.zeros(C)), jax.random.split(key, RB))
        return s, acc, draws  # draws (RB, C, 80)

    base_sigma = jnp.asarray(2.38 / math.sqrt(P.dim) * sd_pilot, jnp.float32)
    kb, kg, km = jax.random.split(P.k_rmh, 3)
    states = jax.jit(jax.vmap(blackjax.normal_random_walk(logdens, base_sigma).init))(jnp.asarray(P.z0, jnp.float32))
    chunk_c, t_c = _compile(rmh_chunk, kb, states, base_sigma)
    t0 = time.perf_counter()
    states, _, _ = _rmh_loop(
        chunk_c, states, base_sigma, list(jax.random.split(kb, cfg["rmh_burn"] // (RB * thin))), RB * thin
    )
    t_burn = time.perf_counter() - t0
    grid = _rmh_grid(P, chunk_c, states, base_sigma, sd_pilot, kg, log)
    best = max(grid, key=lambda g: g["esjd_per_s"])
    sigma = best["factor"] * base_sigma
    tune_s = t_pilot + t_burn + sum(g["sample_s"] for g in grid)
    log(f"blackjax_rmh: f={best['factor']} chosen, compiled in {t_c:.1f}s, tuning {tune_s:.1f}s")
    keys = list(jax.random.split(km, cfg["rmh_steps"] // (RB * thin)))
    rec = {}

    def chunk(w, s):
        s, acc, d = chunk_c(keys[w], s, sigma)
        return s, (acc, d)

    def finish():
        ct = rec["chunk_times"]
        steps = len(ct) * RB * thin
        acc = sum(np.asarray(a, np.float64) for a, _ in rec["outs"]) / steps
        dr = np.swapaxes(np.concatenate([np.asarray(d) for _, d in rec["outs"]]), 0, 1)  # (C, D, 80)
        r = {
            "what": f"blackjax.normal_random_walk on the joint {P.dim}-d density, {C} chains vmapped, sigma = f * "
            f"2.38/sqrt({P.dim}) * posterior sd (pilot sd from {cfg['rmh_pilot_sweeps']} sweeps of "
            "ours_rw), f from a grid by expected squared jump distance per second",
            "grid": grid,
            "factor": best["factor"],
            "tune_s": tune_s,
            "burn_steps": cfg["rmh_burn"],
            "compile_s": t_c,
            **_timing(ct),
            "steps": steps,
            "thin": thin,
            "proposals": float(steps * C),
        }
        r.update(
            proposals_per_s=steps * C / r["sample_s"],
            proposals_per_s_robust=steps * C / r["sample_s_robust"],
            proposal_unit=f"one joint {P.dim}-d move (vs one 2-d site move for the single-site kernels)",
            acceptance=float(np.mean(acc)),
        )
        _draw_stats(P, r, dr)
        log(
            f"blackjax_rmh: sample {r['sample_s']:.2f}s ({steps} steps), acc {r['acceptance']:.2f}, "
            f"min ESS {r['min_ess']:.0f} -> {r['min_ess_per_s']:.3g}/s"
        )
        return r

    return Sampler("blackjax_rmh", _phase(len(keys), P.K, states, chunk, rec), finish, rec)


# ---------------------------------------------------------------------------
# (d) blackjax NUTS, adapted on chain 0, chains vmapped; (d') the same chain by chain
# ---------------------------------------------------------------------------


def _divergence_geometry(P, div, left, right):
    """Smallest node-pair distance at the two ends of each transition's (valid) trajectory."""
    n = P.n

    def closest(zs):  # (D, C, 80) -> min distance (D, C), argmin pair index (D, C)
        X = np.broadcast_to(P.truth, zs.shape[:2] + P.truth.shape).copy()
        X[:, :, P.free] = zs.reshape(zs.shape[:2] + (P.nf, 2))
        dd = np.linalg.norm(X[:, :, :, None] - X[:, :, None], axis=-1)
        dd[:, :, np.arange(n), np.arange(n)] = np.inf
        f = dd.reshape(dd.shape[:2] + (-1,))
        return f.min(-1), f.argmin(-1)

    (ml, al), (mr, ar) = closest(left), closest(right)
    edge_min, edge_pair = np.minimum(ml, mr), np.where(ml <= mr, al, ar)
    divD = np.asarray(div, bool)  # (D, C)
    if not (divD.any() and (~divD).any()):
        return None
    pairs, counts = np.unique(edge_pair[divD], return_counts=True)
    top = int(pairs[np.argmax(counts)])
    return {
        "measure": "smallest node-pair distance at the two ends of each transition's trajectory",
        "n_divergent": int(divD.sum()),
        "chains_with_divergences": int((divD.sum(0) > 0).sum()),
        "median_edge_min_distance_divergent": float(np.median(edge_min[divD])),
        "median_edge_min_distance_other": float(np.median(edge_min[~divD])),
        "q10_edge_min_distance_other": float(np.quantile(edge_min[~divD], 0.1)),
        "most_common_pair_divergent": [top // n, top % n],
        "share_of_divergent_with_that_pair": float(counts.max() / divD.sum()),
        "share_of_other_with_that_pair": float(np.mean(edge_pair[~divD] == top)),
        "true_distance_of_pair": float(np.linalg.norm(P.truth[top // n] - P.truth[top % n])),
    }


def nuts(P, log) -> Sampler:
    """window_adaptation on chain 0, its parameters shared by all vmapped chains; burn-in; sampling."""
    import blackjax
    import jax
    import jax.numpy as jnp

    cfg, C, NB = P.cfg, P.C, P.cfg["nuts_chunk"]
    logdens, z0 = logdens_fn(P), jnp.asarray(P.z0, jnp.float32)
    kw, kb, ks = jax.random.split(P.k_nuts, 3)
    t0 = time.perf_counter()
    (_, params), winfo = blackjax.window_adaptation(blackjax.nuts, logdens).run(kw, z0[0], num_steps=cfg["nuts_warmup"])
    jax.block_until_ready(params)
    t_warm = time.perf_counter() - t0  # includes blackjax's internal jit compilation
    kernel = blackjax.nuts(logdens, **params)

    def nuts_chunk(key, states):
        def body(s, k):
            s, info = jax.vmap(kernel.step)(jax.random.split(k, C), s)
            return s, (
                s.position,
                info.num_integration_steps,
                info.acceptance_rate,
                info.is_divergent,
                info.trajectory_leftmost_state.position,
                info.trajectory_rightmost_state.position,
            )

        return jax.lax.scan(body, states, jax.random.split(key, NB))

    states = jax.jit(jax.vmap(kernel.init))(z0)
    chunk_c, t_c = _compile(nuts_chunk, kb, states)
    t0 = time.perf_counter()
    for k in jax.random.split(kb, cfg["nuts_burn"] // NB) if cfg["nuts_burn"] >= NB else []:
        states, _ = chunk_c(k, states)
    states = jax.block_until_ready(states)
    t_burn = time.perf_counter() - t0
    log(
        f"blackjax_nuts: warmup {t_warm:.1f}s (incl. compile), step size {float(params['step_size']):.3g}, "
        f"chunk compiled in {t_c:.1f}s, burn-in {t_burn:.1f}s"
    )
    keys = list(jax.random.split(ks, cfg["nuts_draws"] // NB))
    rec = dict(kernel=kernel, params=params, burned=states, key=ks, tune_s=t_warm + t_burn)

    def finish():
        cat = lambda j: np.concatenate([np.asarray(o[j]) for o in rec["outs"]])
        dr, nsteps, accr, div = np.swapaxes(cat(0), 0, 1), cat(1), cat(2), cat(3)  # dr (C, D, 80); others (D, C)
        grads, imm = float(nsteps.sum()), params["inverse_mass_matrix"]
        r = {
            "what": f"blackjax NUTS on the joint {P.dim}-d density, window_adaptation on chain 0 "
            f"({cfg['nuts_warmup']} steps, diagonal mass matrix), parameters shared by {C} vmapped chains, "
            f"{cfg['nuts_burn']} burn-in steps per chain",
            "adaptation": "one chain (chain 0), shared step size + diagonal inverse mass matrix",
            "warmup_s": t_warm,
            "warmup_includes_compile": True,
            "warmup_mean_leapfrog_per_step": float(np.asarray(winfo.info.num_integration_steps).mean()),
            "burn_s": t_burn,
            "tune_s": t_warm + t_burn,
            "burn_steps": cfg["nuts_burn"],
            "compile_s": t_c,
            "step_size": float(params["step_size"]),
            "inverse_mass_matrix_range": [float(np.min(imm)), float(np.max(imm))],
            **_timing(rec["chunk_times"]),
            "steps": int(nsteps.shape[0]),
            "mean_leapfrog_per_step": float(nsteps.mean()),
            "max_leapfrog_per_step": int(nsteps.max()),
            "mean_over_steps_of_max_leapfrog_across_chains": float(nsteps.max(axis=1).mean()),
            "gradient_evals": grads,
        }
        r.update(
            gradient_evals_per_s=grads / r["sample_s"],
            acceptance=float(np.mean(accr)),
            divergences=int(div.sum()),
            divergent_transitions_fraction=float(div.mean()),
        )
        _draw_stats(P, r, dr)
        geometry = _divergence_geometry(P, div, cat(4), cat(5))
        if geometry is not None:
            r["divergence_geometry"] = geometry
        log(
            f"blackjax_nuts: sample {r['sample_s']:.2f}s ({r['steps']} draws), {r['mean_leapfrog_per_step']:.1f} "
            f"lf/step (vmapped max {r['mean_over_steps_of_max_leapfrog_across_chains']:.1f}), min ESS "
            f"{r['min_ess']:.0f} -> {r['min_ess_per_s']:.3g}/s, divergences {r['divergences']}"
        )
        return r

    return Sampler("blackjax_nuts", _phase(len(keys), P.K, states, lambda w, s: chunk_c(keys[w], s), rec), finish, rec)


def nuts_sequential(P, src: Sampler, log) -> Sampler:
    """The same NUTS kernel, parameters and burned-in states, one jitted single-chain scan per chain."""
    import jax

    n_d, kernel = P.cfg["nuts_draws"], src.rec["kernel"]

    def nuts_one(key, state):
        def body(s, k):
            s, info = kernel.step(k, s)
            return s, (s.position, info.num_integration_steps, info.is_divergent)

        return jax.lax.scan(body, state, jax.random.split(key, n_d))

    chain_states = [jax.tree_util.tree_map(lambda x, c=c: x[c], src.rec["burned"]) for c in range(P.C)]
    kq = list(jax.random.split(jax.random.fold_in(src.rec["key"], 1), P.C))
    one_c, t_c = _compile(nuts_one, kq[0], chain_states[0])
    rec = {}

    def finish():
        dr, lf, div = (np.stack([np.asarray(o[j]) for o in rec["outs"]]) for j in range(3))  # (C, D, ...)
        r = {
            "what": "the same blackjax NUTS kernel (same step size / mass matrix, same burned-in states), "
            f"run chain by chain without vmap ({P.C} jitted single-chain scans in turn)",
            "tune_s": src.rec["tune_s"],
            "compile_s": t_c,
            **_timing(rec["chunk_times"]),
            "steps": int(dr.shape[1]),
            "mean_leapfrog_per_step": float(lf.mean()),
            "gradient_evals": float(lf.sum()),
        }
        r.update(gradient_evals_per_s=float(lf.sum()) / r["sample_s"], acceptance=None, divergences=int(div.sum()))
        _draw_stats(P, r, dr, with_rmse=False)
        log(
            f"blackjax_nuts_seq: sample {r['sample_s']:.2f}s, {r['gradient_evals_per_s']:.3g} grads/s, min ESS "
            f"{r['min_ess']:.0f} -> {r['min_ess_per_s']:.3g}/s"
        )
        return r

    return Sampler(
        "blackjax_nuts_seq",
        _phase(P.C, P.K, None, lambda c, _: (None, one_c(kq[c], chain_states[c])[1]), rec),
        finish,
        rec,
    )
