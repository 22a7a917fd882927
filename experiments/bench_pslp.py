"""Sampler benchmark on the Fig. 6.3 posterior (thesis Ch.6): ours vs NumPy, blackjax RMH and NUTS, least squares.

    python -m experiments.bench_pslp [--out DIR] [--seed S] [--quick]

One simulated network (4 beacons + 40 sensors, unlimited range, directional
readings, ``gaussian_sqrt`` model), its full posterior over the 80 free sensor
coordinates, sampled in ONE run by

(a) our JAX single-site kernel (``build_sweep``), all 50 chains in the trailing
    axis, jit + ``lax.scan`` over sweeps, per-sensor scales tuned first by
    ``scale_adaptation`` (windows of 10 sweeps, acceptance pooled over chains);
    two proposals: pure Gaussian random walk and the ring mixture
    ``ring_proposal(data, None, 0.1, 0.1)``;
(b) the plain NumPy reference ``NumpyRangeKernel.sweep`` (one chain at a time,
    looped over chains and sweeps), same posterior, same tuned scales;
(c) blackjax random-walk Metropolis on the joint 80-d density (``normal_random_walk``),
    50 chains vmapped, per-coordinate step = f * 2.38 / sqrt(80) * posterior sd
    (pilot sd from (a)), f picked from a small grid by min-ESS/s;
(d) blackjax NUTS, ``window_adaptation`` on ONE chain (chain 0), its step size and
    diagonal inverse mass matrix shared by all 50 vmapped chains;
(e) scipy multi-start weighted least squares, plus the posterior-mean RMSE of (a)
    and the CRLB RMSE.

Equal footing: same posterior, same 50 chains, same starting points (the truth
plus N(0, 1) noise on every sensor coordinate, one draw per chain, shared by all
samplers; each sampler then discards its own burn-in/tuning phase), ESS =
``sensorcal_jax.mcmc.diagnostics.ess`` (bulk) on (chain, draw, 80) arrays of the
sampling phase, ESS/s = min over the 80 coordinates of ESS / wall time of the
sampling phase (compilation excluded: every timed JAX call is AOT-compiled
first and ends in ``block_until_ready``).  NUTS and RMH use the density with the
box prior removed (free nodes' box widened to +-1e4) so that gradients are finite;
ours keeps the library's [0, 100]^2 box (the posterior mass outside it is
negligible here; the sample means are compared in the JSON as a check).

Writes ``DIR/bench_pslp.json`` and prints a table.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

CONFIGS = {
    "full": dict(
        n_chains=50, order="systematic", init_noise=1.0,
        tune_windows=20, tune_window_sweeps=10, burn_sweeps=50, sweeps=2000, thin=1,
        numpy_seconds=5.0, numpy_ring_seconds=3.0,
        rmh_grid=(0.5, 0.75, 1.0, 1.5), rmh_grid_steps=4000, rmh_burn=2000, rmh_steps=40000, rmh_thin=10,
        nuts_warmup=1000, nuts_burn=100, nuts_draws=1000,
        lsq_starts=10,
    ),
    "quick": dict(
        n_chains=50, order="systematic", init_noise=1.0,
        tune_windows=10, tune_window_sweeps=10, burn_sweeps=20, sweeps=400, thin=1,
        numpy_seconds=1.0, numpy_ring_seconds=0.5,
        rmh_grid=(0.75, 1.0), rmh_grid_steps=1000, rmh_burn=500, rmh_steps=6000, rmh_thin=5,
        nuts_warmup=300, nuts_burn=30, nuts_draws=200,
        lsq_starts=10,
    ),
}


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------

def _timed(fn, *args):
    """Run an (AOT-compiled) JAX callable, block on the result, return (out, seconds)."""
    import jax

    t0 = time.perf_counter()
    out = fn(*args)
    out = jax.block_until_ready(out)
    return out, time.perf_counter() - t0


def _compile(fn, *args):
    """AOT-compile ``jax.jit(fn)`` for these arguments; returns (compiled, seconds)."""
    import jax

    t0 = time.perf_counter()
    c = jax.jit(fn).lower(*args).compile()
    return c, time.perf_counter() - t0


def _ess_stats(draws_cdk, seconds):
    """draws (chain, draw, 80) -> dict of min/median ESS, min ESS/s, max split R-hat."""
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


def _fmt(v, nd=3):
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    if not np.isfinite(v):
        return str(v)
    a = abs(v)
    if a != 0 and (a >= 1e5 or a < 1e-2):
        return f"{v:.2e}"
    return f"{v:.{nd}g}" if a < 1000 else f"{v:.0f}"


# ---------------------------------------------------------------------------
# the benchmark
# ---------------------------------------------------------------------------

def run(out_dir: str, seed: int = 0, quick: bool = False, log=print) -> dict:
    import jax
    import jax.numpy as jnp
    import blackjax
    import scipy
    import scipy.optimize

    from sensorcal_jax.io.ranges import validate_range_data
    from sensorcal_jax.localization.pslp import PSLPSettings, prepare_problem
    from sensorcal_jax.localization.proposals import ring_proposal
    from sensorcal_jax.localization.reference import NumpyRangeKernel
    from sensorcal_jax.mcmc.adaptation import scale_adaptation
    from sensorcal_jax.mcmc.single_site import SingleSiteState, build_sweep, gaussian_site_proposal
    from sensorcal_jax.metrics import crlb
    from sensorcal_jax.models.range import (MeasurementModel, build_range_data, data_terms, local_delta,
                                            logdensity, observation_weights)
    from sensorcal_jax.sim.range_network import simulate_range_network

    cfg = dict(CONFIGS["quick" if quick else "full"])
    C = cfg["n_chains"]
    t_start = time.perf_counter()

    # -- the posterior ---------------------------------------------------------
    raw = simulate_range_network(seed, n_sensors=40, n_beacons=4, sensing_range=None, directional=True)
    prob = validate_range_data(raw)
    settings = PSLPSettings()
    pp = prepare_problem(prob, settings)
    data = pp.data  # library box prior [0, 100]^2, beacons pinned
    model = MeasurementModel("gaussian_sqrt")
    terms = data_terms(data)
    n = prob.n_nodes
    free = np.flatnonzero(~pp.fixed)
    nf = free.size
    dim = 2 * nf
    truth = np.asarray(pp.truth, float)
    truth_free = truth[free]
    width = float(np.max(prob.area[1] - prob.area[0]))

    # the same density with the box removed for the free nodes (RMH / NUTS)
    lo_w = np.where(pp.fixed[:, None], pp.lower, -1e4)
    hi_w = np.where(pp.fixed[:, None], pp.upper, 1e4)
    data_wide = build_range_data(prob.ranges, pp.fixed, lo_w, hi_w, directional=prob.directional,
                                 coord_mask=pp.coord_mask)

    # -- common starting points: truth + N(0, init_noise^2) per sensor coordinate
    rng = np.random.default_rng(seed + 1)
    X0 = np.repeat(truth[None], C, axis=0)  # (C, N, 2)
    X0[:, free] += cfg["init_noise"] * rng.standard_normal((C, nf, 2))
    X0[:, free] = np.clip(X0[:, free], prob.area[0] + 1e-3, prob.area[1] - 1e-3)
    z0 = X0[:, free].reshape(C, dim)  # (C, 80) flat free coordinates
    log(f"posterior: N={n} nodes ({nf} free), {int(np.sum(observation_weights(prob.ranges, True)))} readings, "
        f"terms(censored, negative)={terms}, chains={C}, mode={'quick' if quick else 'full'}")

    results: dict = {}
    key = jax.random.key(seed)
    k_a, k_ring, k_rmh, k_nuts = jax.random.split(key, 4)
    sites = jnp.asarray(free, jnp.int32)

    # =========================================================================
    # (a) ours: single-site kernel, chains in the trailing axis
    # =========================================================================
    def make_ours(proposal):
        delta = lambda x, i, new: local_delta(model, data, x, i, new, None, terms)
        sweep = build_sweep(delta, order=cfg["order"], proposal=proposal)
        adapt = scale_adaptation(target=settings.target_accept, alpha=settings.adapt_rate, delta=0.05)
        n_moves = proposal.n_moves

        def run_sweeps(key, st, scales, n_sweeps):
            def body(carry, k):
                st, acc, prop = carry
                st, info = sweep(k, st, scales[:, None], sites, data.coord_mask)
                return (st, acc + info.accepted.sum(-1), prop + info.proposed.sum(-1)), None

            z = jnp.zeros((n_moves, n), jnp.float32)
            (st, acc, prop), _ = jax.lax.scan(body, (st, z, z), jax.random.split(key, n_sweeps))
            return st, acc, prop

        def tune(key, pos):
            """Tuning windows (scales adapted from the random-walk move, pooled over chains) + burn-in."""
            st = SingleSiteState(pos, logdensity(model, data, pos, None, terms))
            k1, k2 = jax.random.split(key)

            def window(carry, k):
                st, ad = carry
                st, acc, prop = run_sweeps(k, st, ad.scale, cfg["tune_window_sweeps"])
                return (st, adapt.update(ad, acc[0], prop[0])), None

            init_scale = jnp.full((n,), width / 10.0, jnp.float32)
            (st, ad), _ = jax.lax.scan(window, (st, adapt.init(init_scale)),
                                       jax.random.split(k1, cfg["tune_windows"]))
            st, _, _ = run_sweeps(k2, st, ad.scale, cfg["burn_sweeps"])
            return st, ad.scale

        def sample(key, st, scales):
            thin = cfg["thin"]

            def body(carry, k):
                st, acc, prop = carry
                st, a, p = run_sweeps(k, st, scales, thin)
                return (st, acc + a, prop + p), st.position[sites]

            z = jnp.zeros((n_moves, n), jnp.float32)
            (st, acc, prop), draws = jax.lax.scan(body, (st, z, z),
                                                  jax.random.split(key, cfg["sweeps"] // thin))
            return st, acc, prop, draws  # draws (D, nf, 2, C)

        return tune, sample

    pos0 = jnp.asarray(np.transpose(X0, (1, 2, 0)), jnp.float32)  # (N, 2, C)
    ours_draws = {}
    for name, proposal, kk in (("ours_rw", gaussian_site_proposal, k_a),
                               ("ours_ring", ring_proposal(data, None, 0.1, 0.1), k_ring)):
        tune, sample = make_ours(proposal)
        kt, ks = jax.random.split(kk)
        tune_c, t_ct = _compile(tune, kt, pos0)
        (st, scales), t_tune = _timed(tune_c, kt, pos0)
        sample_c, t_cs = _compile(sample, ks, st, scales)
        (st2, acc, prop, draws), t_samp = _timed(sample_c, ks, st, scales)
        draws = np.asarray(draws)  # (D, nf, 2, C)
        cdk = np.transpose(draws, (3, 0, 1, 2)).reshape(C, draws.shape[0], dim)
        n_prop = float(np.asarray(prop).sum())
        acc_m = np.asarray(acc).sum(-1) / np.maximum(np.asarray(prop).sum(-1), 1)
        r = {
            "what": f"JAX single-site MH, {'Gaussian random walk' if name == 'ours_rw' else 'ring mixture (p_rot=p_ref=0.1)'}, "
                    f"{cfg['order']} scan, {C} chains in the trailing axis",
            "compile_s": t_ct + t_cs,
            "tune_s": t_tune,
            "tune_sweeps": cfg["tune_windows"] * cfg["tune_window_sweeps"] + cfg["burn_sweeps"],
            "sample_s": t_samp,
            "sweeps": cfg["sweeps"],
            "proposals": n_prop,
            "proposals_per_s": n_prop / t_samp,
            "acceptance": float(np.asarray(acc).sum() / max(n_prop, 1)),
            "acceptance_per_move": [float(a) for a in acc_m],
            "scales": {"min": float(np.asarray(scales)[free].min()), "median": float(np.median(np.asarray(scales)[free])),
                       "max": float(np.asarray(scales)[free].max())},
        }
        r.update(_ess_stats(cdk, t_samp))
        r["ess_per_sweep_min"] = r["min_ess"] / cfg["sweeps"]
        r["mean_free"] = cdk.reshape(-1, nf, 2).mean(0)
        r["sd_free"] = cdk.reshape(-1, dim).std(0)
        r["posterior_mean_rmse"] = _rmse(r["mean_free"], truth_free)
        results[name] = r
        ours_draws[name] = (np.asarray(scales), np.transpose(np.asarray(st2.position), (2, 0, 1)))
        log(f"{name}: tune {t_tune:.2f}s, sample {t_samp:.2f}s ({cfg['sweeps']} sweeps), "
            f"{n_prop / t_samp:.3g} prop/s, min ESS {r['min_ess']:.0f} -> {r['min_ess_per_s']:.3g}/s, "
            f"acc {r['acceptance']:.2f}, compile {t_ct + t_cs:.1f}s")

    # =========================================================================
    # (b) plain NumPy reference kernel (one chain at a time)
    # =========================================================================
    def bench_numpy(scales, Xstart, p_rot, p_ref, seconds, label):
        k = NumpyRangeKernel(model, prob.ranges, pp.lower, pp.upper, directional=prob.directional,
                             p_rotate=p_rot, p_reflect=p_ref, coord_mask=pp.coord_mask)
        nrng = np.random.default_rng(seed + 2)
        X = [np.asarray(Xstart[c], float).copy() for c in range(C)]
        sc = np.asarray(scales, float)
        n_prop = 0
        n_acc = 0
        sweeps = 0
        t0 = time.perf_counter()
        while True:
            for c in range(C):  # one sweep of every chain
                site = free if cfg["order"] == "systematic" else nrng.choice(free, nf)
                noise = nrng.standard_normal((nf, 2))
                # NOTE: always pass 4 aux uniforms; with aux of width 0 (what sweep_randomness gives
                # gaussian_site_proposal) the reference substitutes np.ones(4), and u = 1.0 selects
                # the reflection move even when p_reflect = 0 (see the JSON "findings").
                aux = nrng.uniform(size=(nf, 4))
                log_u = np.log(nrng.uniform(1e-38, 1.0, size=nf))
                X[c], acc, prop = k.sweep(X[c], site, noise, aux, log_u, sc)
                n_prop += int(prop.sum())
                n_acc += int(acc.sum())
            sweeps += 1
            el = time.perf_counter() - t0
            if el >= seconds:
                break
        return {
            "what": f"NumPy NumpyRangeKernel.sweep, {label}, one chain at a time, looped over {C} chains",
            "sample_s": el,
            "sweeps_per_chain": sweeps,
            "proposals": n_prop,
            "proposals_per_s": n_prop / el,
            "acceptance": n_acc / max(n_prop, 1),
        }

    results["numpy_rw"] = bench_numpy(ours_draws["ours_rw"][0], ours_draws["ours_rw"][1], 0.0, 0.0,
                                      cfg["numpy_seconds"], "Gaussian random walk")
    results["numpy_ring"] = bench_numpy(ours_draws["ours_ring"][0], ours_draws["ours_ring"][1], 0.1, 0.1,
                                        cfg["numpy_ring_seconds"], "ring mixture")
    for nm, ours in (("numpy_rw", "ours_rw"), ("numpy_ring", "ours_ring")):
        r = results[nm]
        # same kernel, same scales: its ESS per sweep is that of the JAX run (same distribution of chains)
        r["implied_min_ess_per_s"] = results[ours]["ess_per_sweep_min"] * C * r["sweeps_per_chain"] / r["sample_s"]
        log(f"{nm}: {r['proposals_per_s']:.3g} prop/s over {r['sample_s']:.1f}s "
            f"({r['sweeps_per_chain']} sweeps x {C} chains), acc {r['acceptance']:.2f}")

    # =========================================================================
    # (c), (d): blackjax on the joint 80-d density (box removed), one chain vmapped
    # =========================================================================
    base = jnp.asarray(truth, jnp.float32)  # beacons at their known positions
    free_j = jnp.asarray(free)

    def logdens(z):
        X = base.at[free_j].set(z.reshape(nf, 2))
        return logdensity(model, data_wide, X, None, terms)

    z0_j = jnp.asarray(z0, jnp.float32)
    sd_pilot = np.asarray(results["ours_rw"]["sd_free"], np.float32)

    # ---- (c) RMH ------------------------------------------------------------
    def make_rmh(sigma, n_steps, thin):
        rmh = blackjax.normal_random_walk(logdens, sigma)

        def burn_fn(key, z):
            states = jax.vmap(rmh.init)(z)

            def body(s, k):
                s, _ = jax.vmap(rmh.step)(jax.random.split(k, C), s)
                return s, None

            return jax.lax.scan(body, states, jax.random.split(key, max(cfg["rmh_burn"], 1)))[0]

        def sample_fn(key, states):
            def inner(c, k):
                s, acc = c
                s, info = jax.vmap(rmh.step)(jax.random.split(k, C), s)
                return (s, acc + info.is_accepted.astype(jnp.float32)), None

            def outer(c, k):
                c, _ = jax.lax.scan(inner, c, jax.random.split(k, thin))
                return c, c[0].position

            (s, acc), draws = jax.lax.scan(outer, (states, jnp.zeros(C)), jax.random.split(key, n_steps // thin))
            return s, acc / (n_steps // thin * thin), jnp.swapaxes(draws, 0, 1)

        return burn_fn, sample_fn

    grid = []
    t_grid = 0.0
    base_sigma = 2.38 / math.sqrt(dim) * sd_pilot
    kg, kb, km = jax.random.split(k_rmh, 3)
    burned = None
    for f in cfg["rmh_grid"]:
        burn_fn, sample_fn = make_rmh(jnp.asarray(f * base_sigma), cfg["rmh_grid_steps"], 1)
        bc, _ = _compile(burn_fn, kb, z0_j)
        states, tb = _timed(bc, kb, z0_j)
        sc_, _ = _compile(sample_fn, kg, states)
        (_, acc, dr), ts = _timed(sc_, kg, states)
        st = _ess_stats(np.asarray(dr), ts)
        grid.append({"factor": f, "min_ess_per_s": st["min_ess_per_s"], "acceptance": float(np.mean(acc)),
                     "min_ess": st["min_ess"], "sample_s": ts})
        t_grid += tb + ts
        log(f"  rmh grid f={f}: acc {float(np.mean(acc)):.2f}, min ESS/s {st['min_ess_per_s']:.3g}")
    best = max(grid, key=lambda g: g["min_ess_per_s"])
    burn_fn, sample_fn = make_rmh(jnp.asarray(best["factor"] * base_sigma), cfg["rmh_steps"], cfg["rmh_thin"])
    bc, tcb = _compile(burn_fn, kb, z0_j)
    states, t_burn = _timed(bc, kb, z0_j)
    sc_, tcs = _compile(sample_fn, km, states)
    (_, acc, dr), t_samp = _timed(sc_, km, states)
    dr = np.asarray(dr)
    r = {
        "what": f"blackjax.normal_random_walk on the joint {dim}-d density (box removed), {C} chains vmapped, "
                f"sigma = f * 2.38/sqrt({dim}) * posterior sd (pilot sd from ours_rw), f from a grid",
        "grid": grid, "factor": best["factor"],
        "tune_s": t_grid + t_burn, "burn_steps": cfg["rmh_burn"], "compile_s": tcb + tcs,
        "sample_s": t_samp, "steps": cfg["rmh_steps"], "thin": cfg["rmh_thin"],
        "proposals": float(cfg["rmh_steps"] * C),
        "proposals_per_s": cfg["rmh_steps"] * C / t_samp,
        "proposal_unit": f"one joint {dim}-d move (vs one 2-d site move for the single-site kernels)",
        "acceptance": float(np.mean(acc)),
    }
    r.update(_ess_stats(dr, t_samp))
    r["mean_free"] = dr.reshape(-1, nf, 2).mean(0)
    r["sd_free"] = dr.reshape(-1, dim).std(0)
    r["posterior_mean_rmse"] = _rmse(r["mean_free"], truth_free)
    results["blackjax_rmh"] = r
    log(f"blackjax_rmh: f={best['factor']}, sample {t_samp:.2f}s ({cfg['rmh_steps']} steps), acc {r['acceptance']:.2f}, "
        f"min ESS {r['min_ess']:.0f} -> {r['min_ess_per_s']:.3g}/s")

    # ---- (d) NUTS -----------------------------------------------------------
    kw, kb, ks = jax.random.split(k_nuts, 3)
    t0 = time.perf_counter()
    warmup = blackjax.window_adaptation(blackjax.nuts, logdens)
    (wstate, params), winfo = warmup.run(kw, z0_j[0], num_steps=cfg["nuts_warmup"])
    jax.block_until_ready(params)
    t_warm = time.perf_counter() - t0  # includes blackjax's internal jit compilation
    params = {k: v for k, v in params.items()}
    nuts = blackjax.nuts(logdens, **params)

    def nuts_burn(key, z):
        states = jax.vmap(nuts.init)(z)

        def body(s, k):
            s, _ = jax.vmap(nuts.step)(jax.random.split(k, C), s)
            return s, None

        return jax.lax.scan(body, states, jax.random.split(key, max(cfg["nuts_burn"], 1)))[0]

    def nuts_sample(key, states):
        def body(s, k):
            s, info = jax.vmap(nuts.step)(jax.random.split(k, C), s)
            return s, (s.position, info.num_integration_steps, info.acceptance_rate, info.is_divergent)

        return jax.lax.scan(body, states, jax.random.split(key, cfg["nuts_draws"]))

    bc, tcb = _compile(nuts_burn, kb, z0_j)
    states, t_burn = _timed(bc, kb, z0_j)
    sc_, tcs = _compile(nuts_sample, ks, states)
    (_, (dr, nsteps, accr, div)), t_samp = _timed(sc_, ks, states)
    dr = np.swapaxes(np.asarray(dr), 0, 1)  # (C, D, 80)
    nsteps = np.asarray(nsteps)
    grads = float(nsteps.sum())
    r = {
        "what": f"blackjax NUTS on the joint {dim}-d density (box removed), window_adaptation on chain 0 "
                f"({cfg['nuts_warmup']} steps, diagonal mass matrix), parameters shared by {C} vmapped chains, "
                f"{cfg['nuts_burn']} burn-in steps per chain",
        "adaptation": "one chain (chain 0), shared step size + diagonal inverse mass matrix",
        "warmup_s": t_warm, "warmup_includes_compile": True,
        "tune_s": t_warm + t_burn, "burn_steps": cfg["nuts_burn"], "compile_s": tcb + tcs,
        "step_size": float(params["step_size"]),
        "sample_s": t_samp, "steps": cfg["nuts_draws"],
        "mean_leapfrog_per_step": float(nsteps.mean()),
        "max_leapfrog_per_step": int(nsteps.max()),
        "mean_over_steps_of_max_leapfrog_across_chains": float(nsteps.max(axis=1).mean()),
        "gradient_evals": grads, "gradient_evals_per_s": grads / t_samp,
        "acceptance": float(np.mean(np.asarray(accr))),
        "divergences": int(np.asarray(div).sum()),
    }
    r.update(_ess_stats(dr, t_samp))
    r["mean_free"] = dr.reshape(-1, nf, 2).mean(0)
    r["sd_free"] = dr.reshape(-1, dim).std(0)
    r["posterior_mean_rmse"] = _rmse(r["mean_free"], truth_free)
    results["blackjax_nuts"] = r
    log(f"blackjax_nuts: warmup {t_warm:.2f}s, step {r['step_size']:.3g}, sample {t_samp:.2f}s "
        f"({cfg['nuts_draws']} draws), {r['mean_leapfrog_per_step']:.1f} lf/step (vmapped max "
        f"{r['mean_over_steps_of_max_leapfrog_across_chains']:.1f}), min ESS {r['min_ess']:.0f} -> "
        f"{r['min_ess_per_s']:.3g}/s, divergences {r['divergences']}")

    # =========================================================================
    # (e) scipy multi-start weighted least squares; CRLB
    # =========================================================================
    R = prob.ranges
    wobs = observation_weights(R, prob.directional) > 0
    ii, jj = np.nonzero(wobs)
    rr = R[ii, jj]
    beac = truth.copy()

    def resid(zf):
        X = beac.copy()
        X[free] = zf.reshape(nf, 2)
        diff = X[ii] - X[jj]
        d = np.sqrt(np.sum(diff * diff, 1) + 1e-6)
        return (rr - d) / np.sqrt(d)

    col_i = np.full(n, -1)
    col_i[free] = np.arange(nf)

    def jac(zf):
        X = beac.copy()
        X[free] = zf.reshape(nf, 2)
        diff = X[ii] - X[jj]
        d = np.sqrt(np.sum(diff * diff, 1) + 1e-6)
        dfdd = -d ** -0.5 - 0.5 * (rr - d) * d ** -1.5
        g = (dfdd / d)[:, None] * diff  # d f / d x_i ; d f / d x_j = -g
        J = np.zeros((ii.size, dim))
        rows = np.arange(ii.size)
        for node, sign in ((ii, 1.0), (jj, -1.0)):
            c = col_i[node]
            m = c >= 0
            J[rows[m], 2 * c[m]] += sign * g[m, 0]
            J[rows[m], 2 * c[m] + 1] += sign * g[m, 1]
        return J

    lrng = np.random.default_rng(seed + 3)
    t0 = time.perf_counter()
    fits = []
    for s in range(cfg["lsq_starts"]):
        x0 = lrng.uniform(prob.area[0], prob.area[1], size=(nf, 2)).reshape(-1)
        f = scipy.optimize.least_squares(resid, x0, jac=jac, method="trf",
                                         bounds=(np.tile(prob.area[0], nf), np.tile(prob.area[1], nf)))
        fits.append((float(f.cost), f.x.reshape(nf, 2), int(f.nfev)))
    t_lsq = time.perf_counter() - t0
    best_cost, best_x, _ = min(fits, key=lambda t: t[0])
    cr = crlb(truth, np.flatnonzero(pp.fixed), observation_weights(R, prob.directional), model.kind,
              model.fisher_params())
    results["least_squares"] = {
        "what": f"scipy.optimize.least_squares (trf, analytic Jacobian, box bounds), {cfg['lsq_starts']} uniform "
                "random starts, residuals (r - d)/sqrt(d) over every reading that counts; best cost kept",
        "runtime_s": t_lsq,
        "rmse": _rmse(best_x, truth_free),
        "rmse_per_start": [_rmse(x, truth_free) for _, x, _ in fits],
        "cost_per_start": [c for c, _, _ in fits],
        "n_converged_to_best": int(sum(abs(c - best_cost) < 1e-3 * max(1.0, best_cost) for c, _, _ in fits)),
    }
    results["crlb"] = {"rmse": float(cr["rmse"]), "identifiable": bool(cr["identifiable"])}
    log(f"least squares: {t_lsq:.2f}s, RMSE {results['least_squares']['rmse']:.3f}; "
        f"posterior mean RMSE (ours_ring) {results['ours_ring']['posterior_mean_rmse']:.3f}; CRLB RMSE {cr['rmse']:.3f}")

    # =========================================================================
    # ratios, targets, consistency
    # =========================================================================
    b = results["numpy_rw"]["proposals_per_s"]
    b_ring = results["numpy_ring"]["proposals_per_s"]
    c_ = results["blackjax_rmh"]["min_ess_per_s"]
    d_ = results["blackjax_nuts"]["min_ess_per_s"]
    for nm in ("ours_rw", "ours_ring", "numpy_rw", "numpy_ring", "blackjax_rmh", "blackjax_nuts"):
        r = results[nm]
        ref_b = b_ring if nm.endswith("ring") else b
        r["proposals_per_s_vs_numpy"] = r["proposals_per_s"] / ref_b
        es = r.get("min_ess_per_s", r.get("implied_min_ess_per_s"))
        r["min_ess_per_s_vs_rmh"] = es / c_
        r["min_ess_per_s_vs_nuts"] = es / d_

    # cross-check: do all samplers see the same posterior?  max |mean diff| / pooled sd over coordinates
    ref_mean = results["blackjax_nuts"]["mean_free"].reshape(-1)
    ref_sd = results["blackjax_nuts"]["sd_free"]
    consistency = {}
    for nm in ("ours_rw", "ours_ring", "blackjax_rmh"):
        m = results[nm]["mean_free"].reshape(-1)
        consistency[nm] = {
            "max_abs_mean_diff_over_sd": float(np.max(np.abs(m - ref_mean) / ref_sd)),
            "sd_ratio_range": [float(np.min(results[nm]["sd_free"] / ref_sd)),
                               float(np.max(results[nm]["sd_free"] / ref_sd))],
        }

    targets = {}
    for nm in ("ours_rw", "ours_ring"):
        r = results[nm]
        targets[nm] = {
            "proposals_per_s_vs_numpy_ge_30": {"value": r["proposals_per_s_vs_numpy"],
                                               "met": bool(r["proposals_per_s_vs_numpy"] >= 30)},
            "min_ess_per_s_vs_rmh_ge_5": {"value": r["min_ess_per_s_vs_rmh"], "met": bool(r["min_ess_per_s_vs_rmh"] >= 5)},
            "min_ess_per_s_vs_nuts_ge_1": {"value": r["min_ess_per_s_vs_nuts"],
                                           "met": bool(r["min_ess_per_s_vs_nuts"] >= 1)},
        }

    import blackjax as _bj

    out = {
        "benchmark": "bench_pslp",
        "mode": "quick" if quick else "full",
        "seed": seed,
        "config": cfg,
        "environment": {
            "python": sys.version.split()[0], "jax": jax.__version__, "blackjax": _bj.__version__,
            "numpy": np.__version__, "scipy": scipy.__version__, "backend": jax.default_backend(),
            "devices": [str(d) for d in jax.devices()], "cpu_count": os.cpu_count(),
            "platform": platform.platform(), "dtype": "float32 (JAX), float64 (NumPy / scipy)",
        },
        "problem": {
            "figure": "thesis Fig. 6.3 posterior", "n_beacons": 4, "n_sensors": int(nf), "area": width,
            "sensing_range": None, "directional": True, "model": "gaussian_sqrt (sd = sqrt(d))",
            "free_coordinates": int(dim), "readings": int(wobs.sum()),
            "censored_readings": int(np.sum(wobs & (R <= 0))), "terms": list(terms),
        },
        "protocol": {
            "start": f"every sampler starts chain c at the same point: truth + N(0, {cfg['init_noise']}^2) on "
                     "each sensor coordinate (clipped into the box); each then discards its own tuning/burn-in",
            "ess": "sensorcal_jax.mcmc.diagnostics.ess(method='bulk') on (chain, draw, 80) arrays of the sampling "
                   "phase; min over the 80 sensor coordinates; ESS/s uses the sampling-phase wall time only",
            "timing": "every timed JAX call AOT-compiled first (jit(...).lower(...).compile()), "
                      "jax.block_until_ready at the end; compile and tuning times reported separately",
            "box_prior": "ours: library box [0, area]^2 per sensor (-inf outside). RMH and NUTS: the same density "
                         "built with lower=-1e4, upper=1e4 for the free nodes (box effectively removed) so gradients "
                         "are finite; beacons pinned by substitution",
            "ours_scale_tuning": f"scale_adaptation(target={settings.target_accept}, alpha={settings.adapt_rate}, "
                                 f"delta=0.05), {cfg['tune_windows']} windows x {cfg['tune_window_sweeps']} sweeps, "
                                 "acceptance of the random-walk move pooled over chains, then "
                                 f"{cfg['burn_sweeps']} burn-in sweeps; initial scale area/10",
            "numpy_reference": "same tuned scales and start states as the JAX runs; one sweep of every chain in turn "
                               "until the time budget is spent",
            "nuts_adaptation": "blackjax.window_adaptation on chain 0 only; step size and diagonal inverse mass "
                               "matrix shared by all chains; warmup time includes blackjax's internal compilation",
            "rmh_tuning": "per-coordinate sigma = f * 2.38/sqrt(d) * sd, sd from the ours_rw posterior draws "
                          "(a free diagonal preconditioner for RMH), f chosen by min-ESS/s on short runs",
        },
        "results": results,
        "consistency_vs_nuts": consistency,
        "targets": targets,
        "total_wall_s": time.perf_counter() - t_start,
    }
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items() if k not in ("mean_free", "sd_free")}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def table(out: dict) -> str:
    R = out["results"]
    cols = ["method", "tune s", "sample s", "draws/ch", "min ESS", "minESS/s", "prop/s", "accept",
            "x(b) prop/s", "x(c) ESS/s", "x(d) ESS/s"]
    rows = []
    for nm in ("ours_rw", "ours_ring", "numpy_rw", "numpy_ring", "blackjax_rmh", "blackjax_nuts"):
        r = R[nm]
        ess_s = r.get("min_ess_per_s")
        rows.append([
            nm, _fmt(r.get("tune_s")), _fmt(r["sample_s"]),
            str(r.get("draws_per_chain", r.get("sweeps_per_chain", "-"))),
            _fmt(r.get("min_ess")),
            _fmt(ess_s) if ess_s is not None else f"({_fmt(r['implied_min_ess_per_s'])})",
            _fmt(r["proposals_per_s"]), _fmt(r["acceptance"], 2),
            _fmt(r["proposals_per_s_vs_numpy"]), _fmt(r["min_ess_per_s_vs_rmh"]), _fmt(r["min_ess_per_s_vs_nuts"]),
        ])
    w = [max(len(c), *(len(row[i]) for row in rows)) for i, c in enumerate(cols)]
    line = lambda vals: "  ".join(v.rjust(w[i]) if i else v.ljust(w[i]) for i, v in enumerate(vals))
    s = [line(cols), line(["-" * x for x in w])] + [line(r) for r in rows]
    L = R["least_squares"]
    s.append("")
    s.append(f"least squares ({len(L['rmse_per_start'])} starts): RMSE {L['rmse']:.3f} in {L['runtime_s']:.2f}s "
             f"({L['n_converged_to_best']} starts reached the best cost)")
    s.append(f"posterior-mean RMSE: ours_rw {R['ours_rw']['posterior_mean_rmse']:.3f}, ours_ring "
             f"{R['ours_ring']['posterior_mean_rmse']:.3f}, nuts {R['blackjax_nuts']['posterior_mean_rmse']:.3f}; "
             f"CRLB RMSE {R['crlb']['rmse']:.3f}")
    s.append("(b) rows: ESS/s in parentheses is implied (the JAX run's ESS per sweep x NumPy sweeps/s); "
             "x(b) for ours_ring is vs numpy_ring; RMH prop/s counts joint 80-d moves")
    s.append("targets: " + "; ".join(
        f"{nm}: " + ", ".join(f"{k.split('_vs_')[1]} {v['value']:.3g} {'MET' if v['met'] else 'NOT met'}"
                              for k, v in t.items())
        for nm, t in out["targets"].items()))
    return "\n".join(s)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="runs/bench_pslp", help="output directory (default runs/bench_pslp)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="short chains (< 2 min)")
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    out = run(a.out, seed=a.seed, quick=a.quick, log=lambda m: print(m, flush=True))
    path = os.path.join(a.out, "bench_pslp.json")
    with open(path, "w") as f:
        json.dump(_jsonable(out), f, indent=2)
    print()
    print(table(out))
    print(f"\nwrote {path} (total {out['total_wall_s']:.0f}s)")
    return out


if __name__ == "__main__":
    main()
