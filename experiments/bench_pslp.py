"""Sampler benchmark on the Fig. 6.3 posterior (thesis Ch.6): ours vs NumPy, blackjax RMH and NUTS, least squares.

    python -m experiments.bench_pslp [--out DIR] [--seed S] [--quick]

One simulated network (4 beacons + 40 sensors, unlimited range, directional
readings, ``gaussian_sqrt`` model), its posterior over the 80 free sensor
coordinates, sampled in ONE run by

(a) our JAX single-site kernel (``build_sweep``), all 50 chains in the trailing
    axis, jit + ``lax.scan`` over sweeps, per-sensor scales tuned first by
    ``scale_adaptation`` (windows of 10 sweeps, acceptance pooled over chains);
    two proposals: pure Gaussian random walk (``ours_rw``) and the PSLP default
    mixture ``ring_proposal(data, None, 0.1, 0.1, 0.1, model)`` (``ours_ring``:
    rotations, flips and trilateration jumps, 10% each);
(b) the plain NumPy reference ``NumpyRangeKernel.sweep`` (one chain at a time,
    looped over chains and sweeps), same posterior, same tuned scales;
(c) blackjax random-walk Metropolis on the joint 80-d density
    (``blackjax.normal_random_walk``), 50 chains vmapped, per-coordinate step
    f * 2.38 / sqrt(80) * posterior sd (pilot sd from a short run of (a)), f picked
    from a small grid by expected squared jump distance per second;
(d) blackjax NUTS, ``window_adaptation`` on ONE chain (chain 0), its step size and
    diagonal inverse mass matrix shared by all 50 vmapped chains; also (d') the
    same kernel run chain by chain without vmap (not a stated target; faster here);
(e) scipy multi-start weighted least squares, plus the posterior-mean RMSE of (a)
    and the CRLB RMSE.

Equal footing: the SAME density for all compared samplers (the likelihood with
the free nodes' box prior widened to [-1e4, 1e4], so NUTS gradients are finite;
``ours_rw_box`` additionally samples the library's [0, 100]^2 box for reference),
the same 50 chains and starting points (truth + N(0, 1) noise per sensor
coordinate, one draw per chain; each sampler discards its own tuning/burn-in),
ESS = ``sensorcal_jax.mcmc.diagnostics.ess`` (bulk) on (chain, draw, 80) arrays
of the sampling phase, min over the 80 coordinates, per second of sampling wall
time.  Every timed JAX call is AOT-compiled first and ends in
``block_until_ready``.  The machine is shared, so the sampling phases of all
samplers are run INTERLEAVED (each split into segments, executed round-robin):
load from other processes then hits every sampler alike.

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

# single-threaded BLAS: on the shared 2-core machine a multi-threaded OpenBLAS made the least-squares
# SVDs ~10x slower (thread oversubscription); the NumPy kernel's O(N) vector ops do not use BLAS threads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

METHODS = ("ours_rw", "ours_ring", "ours_rw_box", "numpy_rw", "numpy_ring", "blackjax_rmh", "blackjax_nuts",
           "blackjax_nuts_seq")

CONFIGS = {
    "full": dict(
        n_chains=50, order="systematic", init_noise=1.0, segments=10,
        tune_windows=20, tune_window_sweeps=10, burn_sweeps=50, sweeps=3000, box_variant=True,
        numpy_seconds=5.0, numpy_ring_seconds=3.0,
        rmh_pilot_sweeps=500, rmh_grid=(0.5, 0.75, 1.0), rmh_grid_steps=2000, rmh_burn=1000, rmh_steps=30000,
        rmh_thin=10, rmh_chunk_draws=50,
        nuts_warmup=1000, nuts_burn=100, nuts_draws=300, nuts_chunk=25, nuts_sequential=True,
        lsq_starts=10,
    ),
    "quick": dict(
        n_chains=50, order="systematic", init_noise=1.0, segments=4,
        tune_windows=10, tune_window_sweeps=10, burn_sweeps=20, sweeps=200, box_variant=False,
        numpy_seconds=0.5, numpy_ring_seconds=0.3,
        rmh_pilot_sweeps=100, rmh_grid=(0.75,), rmh_grid_steps=500, rmh_burn=500, rmh_steps=1000,
        rmh_thin=5, rmh_chunk_draws=100,
        nuts_warmup=100, nuts_burn=0, nuts_draws=50, nuts_chunk=25, nuts_sequential=False,
        lsq_starts=2,
    ),
}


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
    from sensorcal_jax.mcmc.single_site import (SingleSiteState, build_sweep, gaussian_site_proposal,
                                                 sweep_randomness)
    from sensorcal_jax.metrics import crlb
    from sensorcal_jax.models.range import (MeasurementModel, build_range_data, data_terms, local_delta,
                                            logdensity, observation_weights)
    from sensorcal_jax.sim.range_network import simulate_range_network

    cfg = dict(CONFIGS["quick" if quick else "full"])
    C = cfg["n_chains"]
    K = cfg["segments"]
    t_start = time.perf_counter()
    load_start = os.getloadavg()

    # -- the posterior ---------------------------------------------------------
    raw = simulate_range_network(seed, n_sensors=40, n_beacons=4, sensing_range=None, directional=True)
    prob = validate_range_data(raw)
    settings = PSLPSettings()
    pp = prepare_problem(prob, settings)
    data_box = pp.data  # library box prior [0, area]^2, beacons pinned
    model = MeasurementModel("gaussian_sqrt")
    terms = data_terms(data_box)
    n = prob.n_nodes
    free = np.flatnonzero(~pp.fixed)
    nf = free.size
    dim = 2 * nf
    truth = np.asarray(pp.truth, float)
    truth_free = truth[free]
    width = float(np.max(prob.area[1] - prob.area[0]))
    # the density every compared sampler uses: the free nodes' box widened to [-1e4, 1e4] (box removed)
    lo_w = np.where(pp.fixed[:, None], pp.lower, -1e4)
    hi_w = np.where(pp.fixed[:, None], pp.upper, 1e4)
    data = build_range_data(prob.ranges, pp.fixed, lo_w, hi_w, directional=prob.directional,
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
    samplers: dict = {}  # name -> generator running its sampling phase segment by segment
    key = jax.random.key(seed)
    k_a, k_ring, k_rmh, k_nuts = jax.random.split(key, 4)
    sites = jnp.asarray(free, jnp.int32)

    # =========================================================================
    # (a) ours: single-site kernel, chains in the trailing axis.  Setup + tuning now, sampling later.
    # =========================================================================
    B = cfg["tune_window_sweeps"]  # sweeps per compiled block (= one tuning window)

    def make_block(proposal, dat):
        """One compiled block of B sweeps (recording every sweep); tuning, burn-in and sampling call it."""
        delta = lambda x, i, new: local_delta(model, dat, x, i, new, None, terms)
        sweep = build_sweep(delta, order=cfg["order"], proposal=proposal)
        n_moves = proposal.n_moves

        def block(key, st, scales):
            def body(carry, k):
                st, acc, prop = carry
                st, info = sweep(k, st, scales[:, None], sites, dat.coord_mask)
                return (st, acc + info.accepted.sum(-1), prop + info.proposed.sum(-1)), st.position[sites]

            z = jnp.zeros((n_moves, n), jnp.float32)
            (st, acc, prop), draws = jax.lax.scan(body, (st, z, z), jax.random.split(key, B))
            return st, acc, prop, draws  # draws (B, nf, 2, C)

        return block

    adapt = scale_adaptation(target=settings.target_accept, alpha=settings.adapt_rate, delta=0.05)
    adapt_update = jax.jit(adapt.update)
    pos0 = jnp.asarray(np.transpose(X0, (1, 2, 0)), jnp.float32)  # (N, 2, C)
    variants = [("ours_rw", gaussian_site_proposal, data, k_a, "Gaussian random walk"),
                ("ours_ring", ring_proposal(data, None, 0.1, 0.1, 0.1, model), data, k_ring,
                 "ring mixture (p_rot=p_ref=p_tri=0.1, the PSLP default)"),
                ("ours_rw_box", gaussian_site_proposal, data_box, jax.random.fold_in(k_a, 7),
                 "Gaussian random walk, library box prior [0, area]^2 (reference, different posterior)")]
    if not cfg["box_variant"]:
        variants = variants[:2]
    ours = {}
    for name, proposal, dat, kk, label in variants:
        st0 = SingleSiteState(pos0, jax.jit(lambda p, d: logdensity(model, d, p, None, terms))(pos0, dat))
        block = make_block(proposal, dat)
        n_tune, n_burn, n_samp = cfg["tune_windows"], cfg["burn_sweeps"] // B, cfg["sweeps"] // B
        keys = list(jax.random.split(kk, n_tune + n_burn + n_samp + 1))
        ad = adapt.init(jnp.full((n,), width / 10.0, jnp.float32))
        block_c, t_c = _compile(block, keys[0], st0, ad.scale)
        jax.block_until_ready(adapt_update(ad, jnp.zeros(n), jnp.ones(n)))  # compile the (tiny) update
        # tuning windows (scales adapted from the random-walk move, pooled over chains), then burn-in
        t0 = time.perf_counter()
        st = st0
        for w in range(n_tune):
            st, acc, prop, _ = block_c(keys[w], st, ad.scale)
            ad = adapt_update(ad, acc[0], prop[0])
        scales = ad.scale
        for w in range(n_burn):
            st, _, _, _ = block_c(keys[n_tune + w], st, scales)
        jax.block_until_ready(st)
        t_tune = time.perf_counter() - t0
        ours[name] = dict(block_c=block_c, st=st, scales=scales, keys=keys[n_tune + n_burn:], n_samp=n_samp,
                          compile_s=t_c, tune_s=t_tune, tune_sweeps=(n_tune + n_burn) * B, label=label,
                          n_moves=proposal.n_moves)
        log(f"{name}: compiled in {t_c:.1f}s, tuned + burned in {t_tune:.2f}s")

    def ours_sampler(name):
        o = ours[name]
        st, ct, outs = o["st"], [], []
        for seg in _segments(o["n_samp"], K):
            for w in seg:
                t1 = time.perf_counter()
                st, acc, prop, d = jax.block_until_ready(o["block_c"](o["keys"][w], st, o["scales"]))
                ct.append(time.perf_counter() - t1)
                outs.append((acc, prop, d))
            yield
        o.update(final=st, chunk_times=ct, outs=outs)

    for name in ours:
        samplers[name] = ours_sampler(name)

    # =========================================================================
    # (b) plain NumPy reference kernel (one chain at a time), started from ours' tuned states
    # =========================================================================
    def numpy_sampler(name, src, p_rot, p_ref, seconds, p_tri=0.0):
        kern = NumpyRangeKernel(model, prob.ranges, lo_w, hi_w, directional=prob.directional,
                                p_rotate=p_rot, p_reflect=p_ref, p_trilat=p_tri, coord_mask=pp.coord_mask)
        nrng = np.random.default_rng(seed + 2)
        X = [np.asarray(v, float).copy() for v in np.transpose(np.asarray(ours[src]["st"].position), (2, 0, 1))]
        sc = np.asarray(ours[src]["scales"], float)
        n_prop = n_acc = 0
        ct = []
        for _ in range(K):
            spent = 0.0
            while spent < seconds / K:
                t1 = time.perf_counter()
                for c in range(C):  # one sweep of every chain
                    site = free if cfg["order"] == "systematic" else nrng.choice(free, nf)
                    noise = nrng.standard_normal((nf, 2))
                    aux = nrng.uniform(size=(nf, 4))  # always 4 uniforms (see numpy_vs_jax_check)
                    log_u = np.log(nrng.uniform(1e-38, 1.0, size=nf))
                    X[c], acc, prop = kern.sweep(X[c], site, noise, aux, log_u, sc)
                    n_prop += int(prop.sum())
                    n_acc += int(acc.sum())
                ct.append(time.perf_counter() - t1)
                spent += ct[-1]
            yield
        el = float(np.sum(ct))
        results[name] = {
            "what": f"NumPy NumpyRangeKernel.sweep ({'ring mixture' if p_rot else 'Gaussian random walk'}), one chain "
                    f"at a time, looped over {C} chains, same posterior / scales as {src}",
            "sample_s": el, "sample_s_robust": _robust(ct), "sweeps_per_chain": len(ct),
            "proposals": n_prop, "proposals_per_s": n_prop / el, "proposals_per_s_robust": n_prop / _robust(ct),
            "acceptance": n_acc / max(n_prop, 1),
        }

    samplers["numpy_rw"] = numpy_sampler("numpy_rw", "ours_rw", 0.0, 0.0, cfg["numpy_seconds"])
    samplers["numpy_ring"] = numpy_sampler("numpy_ring", "ours_ring", 0.1, 0.1, cfg["numpy_ring_seconds"], 0.1)

    # exactness check of the baseline: one JAX random-walk sweep of all chains vs the NumPy kernel fed the same
    # random numbers (sweep_randomness); aux given as zeros(S, 4) and as the (S, 0) array the JAX proposal uses
    kchk = jax.random.fold_in(key, 99)
    sc_rw = ours["ours_rw"]["scales"]
    sweep1 = jax.jit(build_sweep(lambda x, i, new: local_delta(model, data, x, i, new, None, terms),
                                 order=cfg["order"]))
    xs = ours["ours_rw"]["st"].position
    out1, _ = sweep1(kchk, SingleSiteState(xs, jnp.zeros(C, jnp.float32)), sc_rw[:, None], sites, data.coord_mask)
    rnd = sweep_randomness(kchk, sites, 2, (C,), cfg["order"], jnp.float32, 0)
    kref = NumpyRangeKernel(model, prob.ranges, lo_w, hi_w, directional=prob.directional)
    diffs = {"aux_zeros_S_by_4": 0.0, "aux_as_given_S_by_0": 0.0}
    for c in range(5):
        for mode in diffs:
            aux = np.zeros((nf, 4)) if mode == "aux_zeros_S_by_4" else np.asarray(rnd.aux[..., c], float)
            Xc, _, _ = kref.sweep(np.asarray(xs[..., c], float).copy(), np.asarray(rnd.site),
                                  np.asarray(rnd.noise[..., c], float), aux, np.asarray(rnd.log_u[..., c], float),
                                  np.asarray(sc_rw, float))
            diffs[mode] = max(diffs[mode], float(np.max(np.abs(Xc - np.asarray(out1.position[..., c])))))
    results["numpy_vs_jax_check"] = {
        "what": "max |X_numpy - X_jax| after one random-walk sweep from the same state and random numbers, 5 chains",
        **diffs,
    }
    log(f"numpy vs jax one-sweep check: max diff {diffs['aux_zeros_S_by_4']:.2e} (aux zeros(S,4)), "
        f"{diffs['aux_as_given_S_by_0']:.2e} (aux (S,0) as sweep_randomness gives it)")

    # =========================================================================
    # (c), (d): blackjax on the joint 80-d density (same box-free data), one chain's function vmapped
    # =========================================================================
    base = jnp.asarray(truth, jnp.float32)  # beacons at their known positions
    free_j = jnp.asarray(free)

    def logdens(z):
        X = base.at[free_j].set(z.reshape(nf, 2))
        return logdensity(model, data, X, None, terms)

    z0_j = jnp.asarray(z0, jnp.float32)

    # ---- (c) RMH ------------------------------------------------------------
    # pilot posterior sd: a short run of ours_rw from its tuned state (charged to RMH's tuning time)
    o = ours["ours_rw"]
    t0 = time.perf_counter()
    st, pil = o["st"], []
    for w in range(max(cfg["rmh_pilot_sweeps"] // B, 1)):
        st, _, _, d = o["block_c"](jax.random.fold_in(k_rmh, w), st, o["scales"])
        pil.append(d)
    pil = np.concatenate([np.asarray(d) for d in jax.block_until_ready(pil)])  # (D, nf, 2, C)
    sd_pilot = np.transpose(pil, (3, 0, 1, 2)).reshape(-1, dim).std(0)
    t_pilot = time.perf_counter() - t0

    RB, thin = cfg["rmh_chunk_draws"], cfg["rmh_thin"]
    chunk_steps = RB * thin

    def rmh_chunk(key, states, sigma):
        """RB draws, each after `thin` RMH steps of all chains (sigma is an argument: one compile)."""
        rmh = blackjax.normal_random_walk(logdens, sigma)

        def inner(c, k):
            s, acc = c
            s, info = jax.vmap(rmh.step)(jax.random.split(k, C), s)
            return (s, acc + info.is_accepted.astype(jnp.float32)), None

        def outer(c, k):
            c, _ = jax.lax.scan(inner, c, jax.random.split(k, thin))
            return c, c[0].position

        (s, acc), draws = jax.lax.scan(outer, (states, jnp.zeros(C)), jax.random.split(key, RB))
        return s, acc, draws  # draws (RB, C, 80)

    def rmh_loop(states, sigma, keys):
        outs = []
        for k in keys:
            states, acc, d = chunk_c(k, states, sigma)
            outs.append((acc, d))
        outs = jax.block_until_ready(outs)
        acc = sum(np.asarray(a, np.float64) for a, _ in outs) / (len(outs) * chunk_steps)
        return states, acc, np.swapaxes(np.concatenate([np.asarray(d) for _, d in outs]), 0, 1)

    base_sigma = jnp.asarray(2.38 / math.sqrt(dim) * sd_pilot, jnp.float32)
    kb, kg, km = jax.random.split(k_rmh, 3)
    states0 = jax.jit(jax.vmap(blackjax.normal_random_walk(logdens, base_sigma).init))(z0_j)
    chunk_c, t_c_rmh = _compile(rmh_chunk, kb, states0, base_sigma)
    t0 = time.perf_counter()
    rmh_burned, _, _ = rmh_loop(states0, base_sigma, list(jax.random.split(kb, cfg["rmh_burn"] // chunk_steps)))
    t_burn = time.perf_counter() - t0
    grid = []
    for f in cfg["rmh_grid"]:
        t0 = time.perf_counter()
        _, acc, dr = rmh_loop(rmh_burned, f * base_sigma,
                              list(jax.random.split(kg, cfg["rmh_grid_steps"] // chunk_steps)))
        ts = time.perf_counter() - t0
        # squared jump between consecutive (thinned) draws in posterior-sd units, averaged over coordinates;
        # the short runs are far shorter than RMH's autocorrelation time, so their ESS is noise, while the
        # jump distance is a stable proxy (for RWM every component diffuses at the same rate h * acc(h))
        esjd = float(np.mean(np.diff(dr, axis=1) ** 2 / sd_pilot ** 2))
        grid.append({"factor": f, "esjd_per_s": esjd * dr.shape[1] / ts,
                     "min_ess_per_s_short_run": _ess_stats(dr, ts)["min_ess_per_s"],
                     "acceptance": float(np.mean(acc)), "sample_s": ts, "steps": cfg["rmh_grid_steps"]})
        log(f"  rmh grid f={f}: acc {grid[-1]['acceptance']:.2f}, ESJD/s {grid[-1]['esjd_per_s']:.3g}")
    best = max(grid, key=lambda g: g["esjd_per_s"])
    rmh_info = dict(grid=grid, factor=best["factor"], compile_s=t_c_rmh,
                    tune_s=t_pilot + t_burn + sum(g["sample_s"] for g in grid))

    def rmh_sampler():
        sigma = best["factor"] * base_sigma
        keys = list(jax.random.split(km, cfg["rmh_steps"] // chunk_steps))
        states, ct, outs = rmh_burned, [], []
        for seg in _segments(len(keys), K):
            for w in seg:
                t1 = time.perf_counter()
                states, acc, d = jax.block_until_ready(chunk_c(keys[w], states, sigma))
                ct.append(time.perf_counter() - t1)
                outs.append((acc, d))
            yield
        rmh_info.update(chunk_times=ct, outs=outs)

    samplers["blackjax_rmh"] = rmh_sampler()
    log(f"blackjax_rmh: f={best['factor']} chosen, compiled in {t_c_rmh:.1f}s, tuning {rmh_info['tune_s']:.1f}s")

    # ---- (d) NUTS -----------------------------------------------------------
    kw, kb, ks = jax.random.split(k_nuts, 3)
    t0 = time.perf_counter()
    warmup = blackjax.window_adaptation(blackjax.nuts, logdens)
    (_, params), winfo = warmup.run(kw, z0_j[0], num_steps=cfg["nuts_warmup"])
    jax.block_until_ready(params)
    t_warm = time.perf_counter() - t0  # includes blackjax's internal jit compilation
    warm_lf = np.asarray(winfo.info.num_integration_steps)
    nuts = blackjax.nuts(logdens, **params)
    NB = cfg["nuts_chunk"]

    def nuts_chunk(key, states):
        def body(s, k):
            s, info = jax.vmap(nuts.step)(jax.random.split(k, C), s)
            return s, (s.position, info.num_integration_steps, info.acceptance_rate, info.is_divergent,
                       info.trajectory_leftmost_state.position, info.trajectory_rightmost_state.position)

        return jax.lax.scan(body, states, jax.random.split(key, NB))

    nstates0 = jax.jit(jax.vmap(nuts.init))(z0_j)
    nchunk_c, t_c_nuts = _compile(nuts_chunk, kb, nstates0)
    t0 = time.perf_counter()
    nstates = nstates0
    for k in jax.random.split(kb, cfg["nuts_burn"] // NB) if cfg["nuts_burn"] >= NB else []:
        nstates, _ = nchunk_c(k, nstates)
    nstates = jax.block_until_ready(nstates)
    t_nburn = time.perf_counter() - t0
    nuts_info = dict(warmup_s=t_warm, burn_s=t_nburn, compile_s=t_c_nuts, warm_lf=warm_lf)

    def nuts_sampler():
        keys = list(jax.random.split(ks, cfg["nuts_draws"] // NB))
        states, ct, outs = nstates, [], []
        for seg in _segments(len(keys), K):
            for w in seg:
                t1 = time.perf_counter()
                states, o_ = jax.block_until_ready(nchunk_c(keys[w], states))
                ct.append(time.perf_counter() - t1)
                outs.append(o_)
            yield
        nuts_info.update(chunk_times=ct, outs=outs)

    samplers["blackjax_nuts"] = nuts_sampler()
    log(f"blackjax_nuts: warmup {t_warm:.1f}s (incl. compile), step size {float(params['step_size']):.3g}, "
        f"chunk compiled in {t_c_nuts:.1f}s, burn-in {t_nburn:.1f}s")

    # ---- (d') the same NUTS, one chain at a time (no vmap), same parameters and burned-in states
    seq_info = {}
    if cfg["nuts_sequential"]:
        n_d = cfg["nuts_draws"]

        def nuts_one(key, state):
            def body(s, k):
                s, info = nuts.step(k, s)
                return s, (s.position, info.num_integration_steps, info.is_divergent)

            return jax.lax.scan(body, state, jax.random.split(key, n_d))

        chain_states = [jax.tree_util.tree_map(lambda x, c=c: x[c], nstates) for c in range(C)]
        kq = list(jax.random.split(jax.random.fold_in(ks, 1), C))
        one_c, t_c1 = _compile(nuts_one, kq[0], chain_states[0])
        seq_info["compile_s"] = t_c1

        def nuts_seq_sampler():
            ct, outs = [], []
            for seg in _segments(C, K):
                for c in seg:
                    t1 = time.perf_counter()
                    outs.append(jax.block_until_ready(one_c(kq[c], chain_states[c])[1]))
                    ct.append(time.perf_counter() - t1)
                yield
            seq_info.update(chunk_times=ct, outs=outs)

        samplers["blackjax_nuts_seq"] = nuts_seq_sampler()

    # =========================================================================
    # all sampling phases, interleaved: segment s of every sampler, round-robin
    # =========================================================================
    log(f"sampling: {len(samplers)} samplers x {K} interleaved segments ...")
    t0 = time.perf_counter()
    for s in range(K + 1):
        for g in samplers.values():
            next(g, None)
    t_interleaved = time.perf_counter() - t0
    log(f"sampling done in {t_interleaved:.1f}s (all samplers)")

    # =========================================================================
    # results of the sampling phases
    # =========================================================================
    for name, o in ours.items():
        ct = o["chunk_times"]
        t_samp = float(np.sum(ct))
        acc = sum(np.asarray(a, np.float64) for a, _, _ in o["outs"])
        prop = sum(np.asarray(p, np.float64) for _, p, _ in o["outs"])
        draws = np.concatenate([np.asarray(d) for _, _, d in o["outs"]])  # (D, nf, 2, C)
        cdk = np.transpose(draws, (3, 0, 1, 2)).reshape(C, draws.shape[0], dim)
        n_prop = float(prop.sum())
        sc_np = np.asarray(o["scales"])
        r = {
            "what": f"JAX single-site MH, {o['label']}, {cfg['order']} scan, {C} chains in the trailing axis, "
                    f"compiled blocks of {B} sweeps (lax.scan)",
            "compile_s": o["compile_s"], "tune_s": o["tune_s"], "tune_sweeps": o["tune_sweeps"],
            "sample_s": t_samp, "sample_s_robust": _robust(ct), "sweeps": draws.shape[0],
            "proposals": n_prop, "proposals_per_s": n_prop / t_samp, "proposals_per_s_robust": n_prop / _robust(ct),
            "acceptance": float(acc.sum() / max(n_prop, 1)),
            "acceptance_per_move": [float(a) for a in acc.sum(-1) / np.maximum(prop.sum(-1), 1)],
            "proposals_per_move": [float(p) for p in prop.sum(-1)],
            "scales": {"min": float(sc_np[free].min()), "median": float(np.median(sc_np[free])),
                       "max": float(sc_np[free].max())},
        }
        r.update(_ess_stats(cdk, t_samp))
        r["ess_per_sweep_min"] = r["min_ess"] / r["sweeps"]
        r["mean_free"] = cdk.reshape(-1, nf, 2).mean(0)
        r["sd_free"] = cdk.reshape(-1, dim).std(0)
        r["posterior_mean_rmse"] = _rmse(r["mean_free"], truth_free)
        results[name] = r
        log(f"{name}: sample {t_samp:.2f}s ({r['sweeps']} sweeps), {r['proposals_per_s']:.3g} prop/s, "
            f"min ESS {r['min_ess']:.0f} -> {r['min_ess_per_s']:.3g}/s, acc {r['acceptance']:.2f}")

    for nm, src in (("numpy_rw", "ours_rw"), ("numpy_ring", "ours_ring")):
        r = results[nm]
        # same kernel, same scales: the ESS per sweep is that of the JAX run (pooled over the C chains;
        # NumPy did sweeps_per_chain sweeps of every chain)
        r["implied_min_ess_per_s"] = results[src]["ess_per_sweep_min"] * r["sweeps_per_chain"] / r["sample_s"]
        r["implied_min_ess_per_s_robust"] = (results[src]["ess_per_sweep_min"] * r["sweeps_per_chain"]
                                             / r["sample_s_robust"])
        log(f"{nm}: {r['proposals_per_s']:.3g} prop/s over {r['sample_s']:.1f}s "
            f"({r['sweeps_per_chain']} sweeps x {C} chains), acc {r['acceptance']:.2f}")

    ct = rmh_info["chunk_times"]
    t_samp = float(np.sum(ct))
    acc = sum(np.asarray(a, np.float64) for a, _ in rmh_info["outs"]) / (len(ct) * chunk_steps)
    dr = np.swapaxes(np.concatenate([np.asarray(d) for _, d in rmh_info["outs"]]), 0, 1)  # (C, D, 80)
    steps = len(ct) * chunk_steps
    r = {
        "what": f"blackjax.normal_random_walk on the joint {dim}-d density, {C} chains vmapped, sigma = f * "
                f"2.38/sqrt({dim}) * posterior sd (pilot sd from {cfg['rmh_pilot_sweeps']} sweeps of ours_rw), "
                "f from a grid by expected squared jump distance per second",
        "grid": rmh_info["grid"], "factor": rmh_info["factor"],
        "tune_s": rmh_info["tune_s"], "burn_steps": cfg["rmh_burn"], "compile_s": rmh_info["compile_s"],
        "sample_s": t_samp, "sample_s_robust": _robust(ct), "steps": steps, "thin": thin,
        "proposals": float(steps * C), "proposals_per_s": steps * C / t_samp,
        "proposals_per_s_robust": steps * C / _robust(ct),
        "proposal_unit": f"one joint {dim}-d move (vs one 2-d site move for the single-site kernels)",
        "acceptance": float(np.mean(acc)),
    }
    r.update(_ess_stats(dr, t_samp))
    r["mean_free"] = dr.reshape(-1, nf, 2).mean(0)
    r["sd_free"] = dr.reshape(-1, dim).std(0)
    r["posterior_mean_rmse"] = _rmse(r["mean_free"], truth_free)
    results["blackjax_rmh"] = r
    log(f"blackjax_rmh: sample {t_samp:.2f}s ({steps} steps), acc {r['acceptance']:.2f}, "
        f"min ESS {r['min_ess']:.0f} -> {r['min_ess_per_s']:.3g}/s")

    ct = nuts_info["chunk_times"]
    t_samp = float(np.sum(ct))
    cat = lambda j: np.concatenate([np.asarray(o_[j]) for o_ in nuts_info["outs"]])
    dr, nsteps, accr, div = np.swapaxes(cat(0), 0, 1), cat(1), cat(2), cat(3)  # dr (C, D, 80); others (D, C)
    grads = float(nsteps.sum())
    r = {
        "what": f"blackjax NUTS on the joint {dim}-d density, window_adaptation on chain 0 ({cfg['nuts_warmup']} "
                f"steps, diagonal mass matrix), parameters shared by {C} vmapped chains, {cfg['nuts_burn']} "
                "burn-in steps per chain",
        "adaptation": "one chain (chain 0), shared step size + diagonal inverse mass matrix",
        "warmup_s": nuts_info["warmup_s"], "warmup_includes_compile": True,
        "warmup_mean_leapfrog_per_step": float(nuts_info["warm_lf"].mean()),
        "burn_s": nuts_info["burn_s"], "tune_s": nuts_info["warmup_s"] + nuts_info["burn_s"],
        "burn_steps": cfg["nuts_burn"], "compile_s": nuts_info["compile_s"],
        "step_size": float(params["step_size"]),
        "inverse_mass_matrix_range": [float(np.min(params["inverse_mass_matrix"])),
                                      float(np.max(params["inverse_mass_matrix"]))],
        "sample_s": t_samp, "sample_s_robust": _robust(ct), "steps": int(nsteps.shape[0]),
        "mean_leapfrog_per_step": float(nsteps.mean()),
        "max_leapfrog_per_step": int(nsteps.max()),
        "mean_over_steps_of_max_leapfrog_across_chains": float(nsteps.max(axis=1).mean()),
        "gradient_evals": grads, "gradient_evals_per_s": grads / t_samp,
        "acceptance": float(np.mean(accr)),
        "divergences": int(div.sum()),
        "divergent_transitions_fraction": float(div.mean()),
    }
    r.update(_ess_stats(dr, t_samp))
    r["mean_free"] = dr.reshape(-1, nf, 2).mean(0)
    r["sd_free"] = dr.reshape(-1, dim).std(0)
    r["posterior_mean_rmse"] = _rmse(r["mean_free"], truth_free)

    # where do the divergences happen?  smallest node-pair distance at the two ends of each transition's
    # (valid) trajectory; a divergent trajectory stops right after its last valid end
    def closest(zs):  # (D, C, 80) -> min distance (D, C), argmin pair index (D, C)
        X = np.broadcast_to(truth, zs.shape[:2] + truth.shape).copy()
        X[:, :, free] = zs.reshape(zs.shape[:2] + (nf, 2))
        dd = np.linalg.norm(X[:, :, :, None] - X[:, :, None], axis=-1)
        dd[:, :, np.arange(n), np.arange(n)] = np.inf
        f = dd.reshape(dd.shape[:2] + (-1,))
        return f.min(-1), f.argmin(-1)

    (ml, al), (mr, ar) = closest(cat(4)), closest(cat(5))
    edge_min = np.minimum(ml, mr)
    edge_pair = np.where(ml <= mr, al, ar)
    divD = np.asarray(div, bool)  # (D, C)
    if divD.any() and (~divD).any():
        pairs, counts = np.unique(edge_pair[divD], return_counts=True)
        top = int(pairs[np.argmax(counts)])
        r["divergence_geometry"] = {
            "measure": "smallest node-pair distance at the two ends of each transition's trajectory",
            "n_divergent": int(divD.sum()),
            "chains_with_divergences": int((divD.sum(0) > 0).sum()),
            "median_edge_min_distance_divergent": float(np.median(edge_min[divD])),
            "median_edge_min_distance_other": float(np.median(edge_min[~divD])),
            "q10_edge_min_distance_other": float(np.quantile(edge_min[~divD], 0.1)),
            "most_common_pair_divergent": [top // n, top % n],
            "share_of_divergent_with_that_pair": float(counts.max() / divD.sum()),
            "share_of_other_with_that_pair": float(np.mean(edge_pair[~divD] == top)),
            "true_distance_of_pair": float(np.linalg.norm(truth[top // n] - truth[top % n])),
        }
    results["blackjax_nuts"] = r
    log(f"blackjax_nuts: sample {t_samp:.2f}s ({r['steps']} draws), {r['mean_leapfrog_per_step']:.1f} lf/step "
        f"(vmapped max {r['mean_over_steps_of_max_leapfrog_across_chains']:.1f}), min ESS {r['min_ess']:.0f} -> "
        f"{r['min_ess_per_s']:.3g}/s, divergences {r['divergences']}")

    if seq_info:
        ct = seq_info["chunk_times"]
        t_seq = float(np.sum(ct))
        dr_s = np.stack([np.asarray(o_[0]) for o_ in seq_info["outs"]])  # (C, D, 80)
        lf_s = np.stack([np.asarray(o_[1]) for o_ in seq_info["outs"]])
        div_s = np.stack([np.asarray(o_[2]) for o_ in seq_info["outs"]])
        r = {
            "what": "the same blackjax NUTS kernel (same step size / mass matrix, same burned-in states), "
                    f"run chain by chain without vmap ({C} jitted single-chain scans in turn)",
            "tune_s": results["blackjax_nuts"]["tune_s"], "compile_s": seq_info["compile_s"],
            "sample_s": t_seq, "sample_s_robust": _robust(ct), "steps": int(dr_s.shape[1]),
            "mean_leapfrog_per_step": float(lf_s.mean()),
            "gradient_evals": float(lf_s.sum()), "gradient_evals_per_s": float(lf_s.sum()) / t_seq,
            "acceptance": None, "divergences": int(div_s.sum()),
        }
        r.update(_ess_stats(dr_s, t_seq))
        r["mean_free"] = dr_s.reshape(-1, nf, 2).mean(0)
        r["sd_free"] = dr_s.reshape(-1, dim).std(0)
        results["blackjax_nuts_seq"] = r
        log(f"blackjax_nuts_seq: sample {t_seq:.2f}s, {r['gradient_evals_per_s']:.3g} grads/s (vmapped "
            f"{results['blackjax_nuts']['gradient_evals_per_s']:.3g}), min ESS {r['min_ess']:.0f} -> "
            f"{r['min_ess_per_s']:.3g}/s")

    # =========================================================================
    # (e) scipy multi-start weighted least squares; CRLB
    # =========================================================================
    R = prob.ranges
    wobs = observation_weights(R, prob.directional) > 0
    ii, jj = np.nonzero(wobs)
    rr = R[ii, jj]
    col_i = np.full(n, -1)
    col_i[free] = np.arange(nf)

    def _geom(zf):
        X = truth.copy()  # beacons at their known positions
        X[free] = zf.reshape(nf, 2)
        diff = X[ii] - X[jj]
        return diff, np.sqrt(np.sum(diff * diff, 1) + 1e-6)

    def resid(zf):
        _, d = _geom(zf)
        return (rr - d) / np.sqrt(d)

    def jac(zf):
        diff, d = _geom(zf)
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
    for _ in range(cfg["lsq_starts"]):
        x0 = lrng.uniform(prob.area[0], prob.area[1], size=(nf, 2)).reshape(-1)
        f = scipy.optimize.least_squares(resid, x0, jac=jac, method="lm")
        fits.append((float(f.cost), f.x.reshape(nf, 2), int(f.nfev)))
    t_lsq = time.perf_counter() - t0
    best_cost, best_x, _ = min(fits, key=lambda t: t[0])
    # a classical initialisation: each sensor trilaterated from its beacon readings alone, then the joint fit
    t0 = time.perf_counter()
    bidx = np.flatnonzero(pp.fixed)
    xi = np.zeros((nf, 2))
    for a, i in enumerate(free):
        rb = np.concatenate([R[i, bidx], R[bidx, i]])
        pb = np.concatenate([truth[bidx], truth[bidx]])
        ok = np.isfinite(rb)

        def res_i(x, rb=rb[ok], pb=pb[ok]):
            d = np.sqrt(np.sum((pb - x) ** 2, 1) + 1e-6)
            return (rb - d) / np.sqrt(d)

        cands = [scipy.optimize.least_squares(res_i, truth[bidx].mean(0) + off, method="lm")
                 for off in ((10, 10), (-10, 10), (-10, -10), (10, -10))]
        xi[a] = min(cands, key=lambda f: f.cost).x
    f_tri = scipy.optimize.least_squares(resid, xi.reshape(-1), jac=jac, method="lm")
    t_tri = time.perf_counter() - t0
    # the same estimator started at the truth: its error at (presumably) the global minimum
    f_truth = scipy.optimize.least_squares(resid, truth_free.reshape(-1), jac=jac, method="lm")
    cr = crlb(truth, np.flatnonzero(pp.fixed), observation_weights(R, prob.directional), model.kind,
              model.fisher_params())
    results["least_squares"] = {
        "what": f"scipy.optimize.least_squares (method='lm', analytic Jacobian), {cfg['lsq_starts']} starts uniform "
                "in the area, residuals (r - d)/sqrt(d) over every reading that counts; lowest cost kept",
        "runtime_s": t_lsq,
        "rmse": _rmse(best_x, truth_free),
        "best_cost": best_cost,
        "rmse_per_start": [_rmse(x, truth_free) for _, x, _ in fits],
        "cost_per_start": [c for c, _, _ in fits],
        "nfev_per_start": [k for _, _, k in fits],
        "n_starts_reaching_best": int(sum(abs(c - best_cost) < 1e-3 * max(1.0, best_cost) for c, _, _ in fits)),
        "rmse_started_at_truth": _rmse(f_truth.x.reshape(nf, 2), truth_free),
        "cost_started_at_truth": float(f_truth.cost),
        "beacon_trilateration_init": {"runtime_s": t_tri, "rmse_init": _rmse(xi, truth_free),
                                      "rmse": _rmse(f_tri.x.reshape(nf, 2), truth_free), "cost": float(f_tri.cost)},
    }
    results["crlb"] = {"rmse": float(cr["rmse"]), "identifiable": bool(cr["identifiable"])}
    results["posterior_mean_rmse"] = {nm: results[nm]["posterior_mean_rmse"]
                                      for nm in ("ours_rw", "ours_ring", "ours_rw_box", "blackjax_rmh", "blackjax_nuts")
                                      if nm in results}
    log(f"least squares: {t_lsq:.2f}s, RMSE {results['least_squares']['rmse']:.3f}; "
        f"posterior mean RMSE (ours_rw) {results['ours_rw']['posterior_mean_rmse']:.3f}; CRLB RMSE {cr['rmse']:.3f}")

    # =========================================================================
    # ratios, targets, consistency
    # =========================================================================
    for nm in METHODS:
        r = results.get(nm)
        if r is not None and "min_ess" in r:
            r["min_ess_per_s_robust"] = r["min_ess"] / r["sample_s_robust"]
    d_seq = results.get("blackjax_nuts_seq", {}).get("min_ess_per_s")
    d_seq_r = results.get("blackjax_nuts_seq", {}).get("min_ess_per_s_robust")
    robust = {}
    for nm in METHODS:
        if nm not in results:
            continue
        r = results[nm]
        nb = results["numpy_ring" if nm.endswith("ring") else "numpy_rw"]
        pps = r.get("proposals_per_s")
        r["proposals_per_s_vs_numpy"] = None if pps is None else pps / nb["proposals_per_s"]
        es = r.get("min_ess_per_s", r.get("implied_min_ess_per_s"))
        r["min_ess_per_s_vs_numpy_implied"] = es / nb["implied_min_ess_per_s"]
        r["min_ess_per_s_vs_rmh"] = es / results["blackjax_rmh"]["min_ess_per_s"]
        r["min_ess_per_s_vs_nuts"] = es / results["blackjax_nuts"]["min_ess_per_s"]
        r["min_ess_per_s_vs_nuts_seq"] = None if d_seq is None else es / d_seq
        if nm.startswith("ours"):
            er = r["min_ess_per_s_robust"]
            robust[nm] = {
                "proposals_per_s_vs_numpy": r["proposals_per_s_robust"] / nb["proposals_per_s_robust"],
                "min_ess_per_s_vs_rmh": er / results["blackjax_rmh"]["min_ess_per_s_robust"],
                "min_ess_per_s_vs_nuts": er / results["blackjax_nuts"]["min_ess_per_s_robust"],
            }
            if d_seq_r is not None:
                robust[nm]["min_ess_per_s_vs_nuts_seq"] = er / d_seq_r

    # do all samplers see the same posterior?  |mean difference| / sd and sd ratios vs NUTS, per coordinate
    ref_mean = results["blackjax_nuts"]["mean_free"].reshape(-1)
    ref_sd = results["blackjax_nuts"]["sd_free"]
    consistency = {}
    for nm in ("ours_rw", "ours_ring", "ours_rw_box", "blackjax_rmh", "blackjax_nuts_seq"):
        if nm in results:
            m = results[nm]["mean_free"].reshape(-1)
            consistency[nm] = {
                "max_abs_mean_diff_over_sd": float(np.max(np.abs(m - ref_mean) / ref_sd)),
                "sd_ratio_range": [float(np.min(results[nm]["sd_free"] / ref_sd)),
                                   float(np.max(results[nm]["sd_free"] / ref_sd))],
            }

    # findings, with this run's numbers
    chk = results["numpy_vs_jax_check"]
    findings = []
    if chk["aux_as_given_S_by_0"] > 1e-3:
        findings.append(
            "library bug (sensorcal_jax/localization/reference.py, NumpyRangeKernel.sweep): with aux of width 0 -- "
            "what sweep_randomness returns for gaussian_site_proposal (n_aux=0) -- it substitutes a = np.ones(4); "
            "propose() then has sel = 1.0 and `want_ref = sel >= 1.0 - p_reflect` is True for p_reflect = 0, so a "
            "'pure random walk' NumPy kernel makes reflection moves and does not reproduce the JAX chain "
            f"(one-sweep max |X_numpy - X_jax| {chk['aux_as_given_S_by_0']:.3g}, vs {chk['aux_zeros_S_by_4']:.2g} "
            "with aux = zeros(S, 4)). Fix: default to np.zeros(4). This benchmark passes (S, 4) aux.")
    else:
        findings.append(
            "the NumPy baseline reproduces the JAX random-walk sweep from the same random numbers (max |dX| "
            f"{chk['aux_as_given_S_by_0']:.2g} with the (S, 0) aux, {chk['aux_zeros_S_by_4']:.2g} with zeros(S, 4)).")
    if "blackjax_nuts_seq" in results:
        v, q = results["blackjax_nuts"], results["blackjax_nuts_seq"]
        findings.append(
            f"vmapped blackjax NUTS ran {q['min_ess_per_s'] / v['min_ess_per_s']:.2f}x slower in ESS/s than the same "
            f"kernel run chain by chain ({v['gradient_evals_per_s']:.3g} vs {q['gradient_evals_per_s']:.3g} "
            "gradient evaluations/s): vmap puts the chain axis first (strided neighbour gathers) and every "
            f"vmapped step waits for the longest trajectory (mean {v['mean_leapfrog_per_step']:.1f} leapfrogs per "
            f"chain, mean per-step max over chains {v['mean_over_steps_of_max_leapfrog_across_chains']:.1f}).")
    rr_, rw_ = results["ours_ring"], results["ours_rw"]
    findings.append(
        f"ring_proposal costs {rw_['proposals_per_s'] / rr_['proposals_per_s']:.2f}x more per proposal than the "
        f"plain random walk, and on this unimodal posterior its rotation / reflection / trilateration moves are "
        f"accepted {rr_['acceptance_per_move'][1]:.3f} / {rr_['acceptance_per_move'][2]:.3f} / "
        f"{rr_['acceptance_per_move'][3] if len(rr_['acceptance_per_move']) > 3 else float('nan'):.3f} of the time, "
        "so its min ESS "
        f"per sweep is {rr_['ess_per_sweep_min'] / rw_['ess_per_sweep_min']:.2f}x that of the random walk: net "
        f"{rw_['min_ess_per_s'] / rr_['min_ess_per_s']:.2f}x lower min-ESS/s (it exists for flip ambiguities of "
        "sparse / early-stage posteriors, which this one does not have; the trilateration jumps rescue particles "
        "stranded in box corners in the beacon-only stage).")
    if "ours_rw_box" in results:
        b_ = results["ours_rw_box"]
        findings.append(
            f"the box prior matters for mixing: with the library's [0, {width:g}]^2 box the same random-walk kernel "
            f"has min ESS/sweep {b_['ess_per_sweep_min']:.3g} vs {rw_['ess_per_sweep_min']:.3g} without it "
            f"(sd ratio vs the box-free posterior down to {consistency['ours_rw_box']['sd_ratio_range'][0]:.2f}: "
            "sensors within a few units of the edge are truncated, which also stiffens the network's slow "
            "collective modes). All compared samplers use the box-free density.")
    if "divergence_geometry" in results["blackjax_nuts"]:
        g = results["blackjax_nuts"]["divergence_geometry"]
        near = g["median_edge_min_distance_divergent"] < g["q10_edge_min_distance_other"]
        findings.append(
            f"NUTS had {results['blackjax_nuts']['divergences']} divergent transitions "
            f"({100 * results['blackjax_nuts']['divergent_transitions_fraction']:.2f}%, in "
            f"{g['chains_with_divergences']} of {C} chains). Smallest node-pair distance at the ends of the "
            f"trajectory: median {g['median_edge_min_distance_divergent']:.3g} for divergent vs "
            f"{g['median_edge_min_distance_other']:.3g} for other transitions (10% quantile "
            f"{g['q10_edge_min_distance_other']:.3g}); pair {g['most_common_pair_divergent']} (true distance "
            f"{g['true_distance_of_pair']:.2f}) in {100 * g['share_of_divergent_with_that_pair']:.0f}% of divergent vs "
            f"{100 * g['share_of_other_with_that_pair']:.0f}% of other transitions. "
            + ("The divergent trajectories run two sensors into each other: the sd = sqrt(d) model has a wall "
               "at d -> 0 (-(r - d)^2 / 2d) that a fixed-step leapfrog crosses badly (a model property, not a bug)."
               if near else
               "The divergences are not explained by near-collisions of sensors; cause not identified here."))
    L = results["least_squares"]
    findings.append(
        f"multi-start least squares from uniform random starts lands in local minima (best of {len(L['rmse_per_start'])}: "
        f"RMSE {L['rmse']:.2f}, {L['n_starts_reaching_best']} start(s) at the best cost); started from beacon "
        f"trilateration it reaches RMSE {L['beacon_trilateration_init']['rmse']:.3f}, the same minimum as when "
        f"started at the truth ({L['rmse_started_at_truth']:.3f}); CRLB RMSE {results['crlb']['rmse']:.3f}.")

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
        if r["min_ess_per_s_vs_nuts_seq"] is not None:
            targets[nm]["extra_min_ess_per_s_vs_nuts_seq_ge_1"] = {
                "value": r["min_ess_per_s_vs_nuts_seq"], "met": bool(r["min_ess_per_s_vs_nuts_seq"] >= 1),
                "note": "not a stated target: NUTS run chain by chain without vmap (faster on this CPU)"}

    out = {
        "benchmark": "bench_pslp",
        "mode": "quick" if quick else "full",
        "seed": seed,
        "config": cfg,
        "environment": {
            "python": sys.version.split()[0], "jax": jax.__version__, "blackjax": blackjax.__version__,
            "numpy": np.__version__, "scipy": scipy.__version__, "backend": jax.default_backend(),
            "devices": [str(d) for d in jax.devices()], "cpu_count": os.cpu_count(),
            "platform": platform.platform(), "dtype": "float32 (JAX), float64 (NumPy / scipy)",
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
        },
        "problem": {
            "figure": "thesis Fig. 6.3 posterior", "n_beacons": 4, "n_sensors": int(nf), "area": width,
            "sensing_range": None, "directional": True, "model": "gaussian_sqrt (sd = sqrt(d))",
            "free_coordinates": int(dim), "readings": int(wobs.sum()),
            "censored_readings": int(np.sum(wobs & (R <= 0))), "terms": list(terms),
        },
        "protocol": {
            "start": f"every sampler starts chain c at the same point: truth + N(0, {cfg['init_noise']}^2) on "
                     "each sensor coordinate (clipped into the box); each then discards its own tuning/burn-in "
                     "(the NumPy baseline, which is only timed, continues from ours' tuned states)",
            "ess": "sensorcal_jax.mcmc.diagnostics.ess(method='bulk') on (chain, draw, 80) arrays of the sampling "
                   "phase; min over the 80 sensor coordinates; ESS/s uses the sampling-phase time only",
            "timing": "every timed JAX call AOT-compiled first (jit(...).lower(...).compile()); a sampling phase is "
                      "a loop of compiled chunks (lax.scan inside), each ended by jax.block_until_ready and timed; "
                      f"sample_s = sum of its chunk times. The sampling phases of all samplers are split into {K} "
                      "segments and run interleaved (round-robin), so load from other processes on the shared "
                      "machine hits all samplers alike; sample_s_robust = median chunk time x number of chunks "
                      "(ratios_load_robust) as a second check. Compile and tuning times are reported separately",
            "density": "all compared samplers (ours_rw, ours_ring, numpy_*, RMH, NUTS) use the SAME density: the "
                       "Ch.6 likelihood with the free nodes' box widened to [-1e4, 1e4] (box effectively removed, "
                       "so NUTS gradients are finite); beacons pinned (lower = upper; substituted for RMH / NUTS). "
                       "ours_rw_box samples the library's [0, area]^2 box prior (the thesis' posterior) for reference",
            "ours_scale_tuning": f"scale_adaptation(target={settings.target_accept}, alpha={settings.adapt_rate}, "
                                 f"delta=0.05), {cfg['tune_windows']} windows x {cfg['tune_window_sweeps']} sweeps, "
                                 "acceptance of the random-walk move pooled over chains, then "
                                 f"{cfg['burn_sweeps']} burn-in sweeps; initial scale area/10",
            "numpy_reference": "same posterior and tuned scales as the JAX runs, started from their tuned states; one "
                               "sweep of every chain in turn until the time budget is spent; checked to reproduce "
                               "the JAX sweep from the same random numbers (numpy_vs_jax_check)",
            "nuts_adaptation": "blackjax.window_adaptation on chain 0 only; step size and diagonal inverse mass "
                               "matrix shared by all chains; warmup time includes blackjax's internal compilation",
            "rmh_tuning": "per-coordinate sigma = f * 2.38/sqrt(d) * sd, sd from a short ours_rw pilot run "
                          "(a free diagonal preconditioner for RMH; pilot time charged to RMH tuning), f chosen by "
                          "expected squared jump distance per second on short runs from the burned-in states",
        },
        "results": results,
        "consistency_vs_nuts": consistency,
        "findings": findings,
        "ratios_load_robust": robust,
        "targets": targets,
        "interleaved_sampling_wall_s": t_interleaved,
        "total_wall_s": time.perf_counter() - t_start,
        "load_average_start_end": [list(load_start), list(os.getloadavg())],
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
            "x(b) prop/s", "x(c) ESS/s", "x(d) ESS/s", "x(d') ESS/s"]
    rows = []
    for nm in METHODS:
        if nm not in R:
            continue
        r = R[nm]
        ess_s = r.get("min_ess_per_s")
        rows.append([
            nm, _fmt(r.get("tune_s")), _fmt(r["sample_s"]),
            str(r.get("draws_per_chain", r.get("sweeps_per_chain", "-"))),
            _fmt(r.get("min_ess")),
            _fmt(ess_s) if ess_s is not None else f"({_fmt(r['implied_min_ess_per_s'])})",
            _fmt(r.get("proposals_per_s")), _fmt(r.get("acceptance"), 2),
            _fmt(r["proposals_per_s_vs_numpy"]), _fmt(r["min_ess_per_s_vs_rmh"]), _fmt(r["min_ess_per_s_vs_nuts"]),
            _fmt(r["min_ess_per_s_vs_nuts_seq"]),
        ])
    w = [max(len(c), *(len(row[i]) for row in rows)) for i, c in enumerate(cols)]
    line = lambda vals: "  ".join(v.rjust(w[i]) if i else v.ljust(w[i]) for i, v in enumerate(vals))
    s = [line(cols), line(["-" * x for x in w])] + [line(r) for r in rows]
    L = R["least_squares"]
    s.append("")
    s.append(f"least squares ({len(L['rmse_per_start'])} random starts): RMSE {L['rmse']:.3f} in {L['runtime_s']:.2f}s "
             f"({L['n_starts_reaching_best']} starts reached the best cost); started at the truth: RMSE "
             f"{L['rmse_started_at_truth']:.3f}; from beacon trilateration: RMSE "
             f"{L['beacon_trilateration_init']['rmse']:.3f} in {L['beacon_trilateration_init']['runtime_s']:.2f}s")
    s.append("posterior-mean RMSE: " + ", ".join(f"{k} {v:.3f}" for k, v in R["posterior_mean_rmse"].items())
             + f"; CRLB RMSE {R['crlb']['rmse']:.3f}")
    s.append("(b) rows: ESS/s in parentheses is implied (the JAX run's ESS per sweep x NumPy sweeps/s); "
             "x(b) for ours_ring is vs numpy_ring; RMH prop/s counts joint 80-d moves; "
             "(d') = blackjax_nuts_seq, the same NUTS run chain by chain without vmap; "
             "ours_rw_box samples a different (box-truncated) posterior")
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
    print("\nload-robust ratios (median chunk time x chunks): " + "; ".join(
        f"{nm}: " + ", ".join(f"{k.replace('min_ess_per_s_', 'ESS/s ').replace('proposals_per_s_', 'prop/s ')} {v:.3g}"
                              for k, v in d.items()) for nm, d in out["ratios_load_robust"].items()))
    print("\nfindings:")
    for f in out["findings"]:
        print(" - " + f)
    print(f"\nwrote {path} (total {out['total_wall_s']:.0f}s)")
    return out


if __name__ == "__main__":
    main()
