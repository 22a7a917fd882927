"""The samplers of ``experiments.bench_pslp``, each set up and tuned by one function.

Each returns a ``Sampler``: its sampling phase as a generator (one interleaved
segment per ``next``) and ``finish()``, its results once the phase has run.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np

from experiments._bench_sampler import (
    Sampler,
    _compile,
    _draw_stats,
    _ess_stats,
    _phase,
    _segments,  # noqa: F401 (tests/test_bench_pslp.py imports it from here)
    _timing,
)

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
