"""The samplers of ``experiments.bench_robot`` (parts (a) and (b)), each set up by one function.

Each returns a ``Sampler`` of ``experiments._bench_pslp_samplers`` (its sampling phase as a generator, one
interleaved segment per ``next``, and ``finish()``), so the phases run round-robin like the pslp bench's.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np

from experiments._bench_sampler import Sampler, _compile, _phase, _timing, nuts_burn_in


class CompileMeter:
    """Sums JAX's compile-pipeline durations (tracing, lowering, backend compile) and persistent-cache hits, from
    ``jax.monitoring`` listeners registered once per process; ``since(snapshot)`` is what happened after it."""

    _totals: dict = {}
    _registered = False

    def __init__(self):
        import jax

        if not CompileMeter._registered:
            t = CompileMeter._totals
            jax.monitoring.register_event_duration_secs_listener(lambda e, d, **k: t.__setitem__(e, t.get(e, 0.0) + d))
            jax.monitoring.register_event_listener(lambda e, **k: t.__setitem__(e, t.get(e, 0.0) + 1))
            CompileMeter._registered = True

    def snapshot(self) -> dict:
        return dict(self._totals)

    def since(self, snap) -> dict:
        get = lambda k: self._totals.get(k, 0.0) - snap.get(k, 0.0)
        return {
            "trace_s": get("/jax/core/compile/jaxpr_trace_duration"),
            "lower_s": get("/jax/core/compile/jaxpr_to_mlir_module_duration"),
            "backend_compile_s": get("/jax/core/compile/backend_compile_duration"),
            "persistent_cache_hits": int(get("/jax/compilation_cache/cache_hits")),
        }


def _timed(fn, *a):
    import jax

    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*a))
    return out, time.perf_counter() - t0


def problem(cfg, seed, log) -> SimpleNamespace:
    """The simulated log, its model, MAP, Laplace square root, the restarts' starts; ours tuned as
    ``localize_robot`` does it (same functions, same keys: its draws are ``localize_robot``'s for this seed)."""
    import jax
    import jax.numpy as jnp

    from sensorcal_jax.localization.robot import sampler as R
    from sensorcal_jax.localization.robot.optimize import map_estimate
    from sensorcal_jax.mcmc import runner
    from sensorcal_jax.mcmc.adaptation import scale_adaptation
    from sensorcal_jax.sim import simulate_robot

    meter, snap, ph = CompileMeter(), None, {}
    snap = meter.snapshot()
    st = R.RobotSettings()
    rlog = simulate_robot(
        n_sensors=cfg["n_sensors"], n_steps=cfg["n_steps"], noise="moderate", kind="relative_pose", seed=seed
    )
    model = R.model_of(rlog)
    T, d = model.odometry.shape
    if T * d > R.MAX_DENSE_LAPLACE:
        raise ValueError(f"bench_robot: {T * d} path coordinates > MAX_DENSE_LAPLACE; the default kernel is pCN there")
    mapres, ph["map_s"] = _timed(lambda: map_estimate(model, st.map_optimizer, st.map_steps))
    sqrt_cov, ph["laplace_s"] = _timed(lambda: R.laplace_sqrt_cov(model, mapres.increments))
    target = R.build_target(model)
    pos0, ph["starts_s"] = _timed(
        lambda: R._starts(
            target, model, mapres, st.n_restarts, st.init_spread, np.random.default_rng(seed), True, sqrt_cov
        )
    )
    # the joint (non-RB) sampler's starts: the same path starts (same rng stream first), sensors drawn around
    # their conditional given each start path
    joint0 = R._starts(
        R.build_target(model, True, False),
        model,
        mapres,
        st.n_restarts,
        st.init_spread,
        np.random.default_rng(seed),
        False,
        sqrt_cov,
    )
    state = jax.jit(target.algorithm.init)(pos0)
    # "sweep+rw": a sweep, then the block moves (localize_robot's mode for a dense Laplace, as here)
    kernel, counts, tune_counts = R._kernel(st, "sweep+rw")
    dt = model.odometry.dtype
    scales0 = jnp.concatenate([target.scales, jnp.asarray([2.38 / math.sqrt(T * d)], dt)])
    extra = (model, jnp.asarray(sqrt_cov, dt))
    tuning = runner.Tuning(scale_adaptation(target=st.target_accept), st.tune_windows, st.window_sweeps, tune_counts)
    k_run, k_draw = jax.random.split(jax.random.PRNGKey(seed))
    (state, scales, _), ph["warm_up_s"] = _timed(
        lambda: runner.warm_up(kernel, k_run, state, scales0, tuning, st.burn_in, extra)
    )
    ph["setup_compile"] = meter.since(snap)
    log(
        f"problem: {T} steps, {model.n_sensors} sensors, {rlog.n_sightings} sightings; MAP {ph['map_s']:.1f}s, "
        f"Laplace {ph['laplace_s']:.1f}s, warm-up {ph['warm_up_s']:.1f}s (all incl. compile)"
    )
    return SimpleNamespace(
        cfg=cfg,
        seed=seed,
        K=cfg["segments"],
        settings=st,
        log=rlog,
        model=model,
        T=T,
        d=d,
        n=model.n_sensors,
        C=st.n_restarts,
        mapres=mapres,
        sqrt_cov=sqrt_cov,
        target=target,
        pos0=pos0,
        joint0=joint0,
        kernel=kernel,
        counts=counts,
        state=state,
        scales=scales,
        extra=extra,
        k_draw=k_draw,
        phases=ph,
        meter=meter,
        per_sweep=T + st.block_moves,
    )


# ---------------------------------------------------------------------------
# (a) proposals per second: the JAX kernel vs the NumPy reference of the same kernel
# ---------------------------------------------------------------------------


def jax_kernel(P, log) -> Sampler:
    """Compiled chunks of ``kernel_chunk_sweeps`` kernel steps (runner.run_steps), 4 restarts in the trailing axis."""
    import jax

    from sensorcal_jax.mcmc import runner

    n = P.cfg["kernel_chunk_sweeps"]
    fn = lambda k, s, sc, ex: runner.run_steps(P.kernel, k, s, (sc, ex), n, P.counts)
    key = jax.random.fold_in(P.k_draw, 10_000)
    chunk_c, t_c = _compile(fn, key, P.state, P.scales, P.extra)
    log(f"jax_kernel: chunk of {n} sweeps compiled in {t_c:.1f}s")
    rec = {}

    def finish():
        n_prop = len(rec["chunk_times"]) * n * P.per_sweep * P.C
        r = {
            "what": f"localization.robot.sampler._kernel (sweep of {P.T} whitened increments in shuffled order + "
            f"{P.settings.block_moves} block moves), {P.C} restarts in the trailing axis, compiled chunks "
            f"of {n} steps (runner.run_steps), float32",
            "compile_s": t_c,
            **_timing(rec["chunk_times"]),
            "sweeps_per_chain": len(rec["chunk_times"]) * n,
            "proposals": n_prop,
        }
        r.update(
            proposals_per_s=n_prop / r["sample_s"],
            proposals_per_s_robust=n_prop / r["sample_s_robust"],
            seconds_per_sweep=r["sample_s"] / r["sweeps_per_chain"],
        )
        return r

    return Sampler(
        "jax_kernel",
        _phase(
            P.cfg["kernel_chunks"],
            P.K,
            P.state,
            lambda w, s: chunk_c(jax.random.fold_in(key, w), s, P.scales, P.extra),
            rec,
        ),
        finish,
        rec,
    )


def numpy_kernel(P, log) -> Sampler:
    """The NumPy reference step (robot.sampler_reference.kernel_step) of all 4 restarts, from ours' tuned state,
    with its tuned scales and the same Laplace square root, for ``numpy_seconds`` in all."""
    from sensorcal_jax.localization.robot import sampler_reference as sref

    rec = dict(chunk_times=[], accepted=0)
    budget = P.cfg["numpy_seconds"] / P.K

    def phase():
        rng = np.random.default_rng(P.seed + 2)
        w = np.asarray(P.state.position, float)
        lp = sref.logdensity(w, P.log, P.log.noise)
        sc, S = np.asarray(P.scales, float), np.asarray(P.sqrt_cov, float)
        for _ in range(P.K):
            spent = 0.0
            while spent < budget:
                rnd = sref.draw_randomness(rng, P.T, P.d, P.C, P.settings.block_moves)
                t1 = time.perf_counter()
                w, lp, acc, bacc = sref.kernel_step(w, lp, P.log, P.log.noise, sc, rnd, S)
                rec["chunk_times"].append(time.perf_counter() - t1)
                rec["accepted"] += int(acc.sum() + bacc.sum())
                spent += rec["chunk_times"][-1]
            yield
        t1 = time.perf_counter()
        for _ in range(20):
            sref.logdensity(w[..., 0], P.log, P.log.noise)
        rec["logdensity_s"] = (time.perf_counter() - t1) / 20

    def finish():
        ct = rec["chunk_times"]
        n_prop = len(ct) * P.per_sweep * P.C
        r = {
            "what": "robot.sampler_reference.kernel_step (plain NumPy, loop densities of "
            "models/robot_reference.py, chain by chain, float64), same state / scales / Laplace square "
            "root as jax_kernel; its exactness against the JAX kernel: tests/test_robot_sampler_reference.py",
            **_timing(ct),
            "sweeps_per_chain": len(ct),
            "proposals": n_prop,
        }
        r.update(
            proposals_per_s=n_prop / r["sample_s"],
            proposals_per_s_robust=n_prop / r["sample_s_robust"],
            seconds_per_sweep=r["sample_s"] / max(len(ct), 1),
            acceptance=rec["accepted"] / max(n_prop, 1),
            logdensity_s_one_chain=rec["logdensity_s"],
        )
        return r

    return Sampler("numpy_kernel", phase(), finish, rec)


# ---------------------------------------------------------------------------
# (b) min-ESS per second over the sensors' x, y
# ---------------------------------------------------------------------------


def sensor_stats(xy, seconds, means=None) -> dict:
    """(chain, draw, n, 2) sensor draws -> min / median bulk ESS, min ESS/s, max split R-hat, mean, sd, MCSE;
    ``means`` (same shape, RB conditional means): their ESS and the stop rule's PSRF too."""
    from sensorcal_jax.mcmc.diagnostics import ess, psrf, split_rhat

    x = np.asarray(xy, np.float64).reshape(xy.shape[0], xy.shape[1], -1)
    e = np.asarray(ess(x, "bulk"))
    sd = x.reshape(-1, x.shape[-1]).std(0, ddof=1)
    r = {
        "chains": int(x.shape[0]),
        "draws_per_chain": int(x.shape[1]),
        "min_ess": float(e.min()),
        "median_ess": float(np.median(e)),
        "min_ess_per_s": float(e.min() / seconds),
        "max_split_rhat": float(np.nanmax(split_rhat(x))),
        "worst_coord": int(np.argmin(e)),
        "mean": x.reshape(-1, x.shape[-1]).mean(0),
        "sd": sd,
        "mcse": sd / np.sqrt(e),
    }
    if means is not None:
        m = np.asarray(means, np.float64).reshape(x.shape)
        r.update(
            min_ess_conditional_means=float(np.asarray(ess(m, "bulk")).min()),
            psrf_conditional_means=float(np.nanmax(psrf(m))),
        )
    return r


def _rb_draws(mean, cov, seed):
    """One draw from each RB conditional N(mean, cov): (chain, draw, n, 2) as RobotPosterior.from_draws."""
    L = np.linalg.cholesky(np.asarray(cov, float))
    eps = np.random.default_rng([seed, 7]).standard_normal(mean.shape)
    return mean + np.einsum("cdnij,cdnj->cdni", L, eps)


def ours(P, log) -> Sampler:
    """localize_robot's sampling phase for ``ours_draws`` draws: its chunk (runner.draw with its extractor) and keys
    (chunk i: fold_in(k_draw, i)), from its tuned state; AOT-compiled first."""
    import jax

    from sensorcal_jax.localization.robot import sampler as R
    from sensorcal_jax.mcmc import runner

    cd, st = P.cfg["ours_chunk_draws"], P.settings
    ex = R._extractor(st)
    fn = lambda k, s, p, m: runner.draw(P.kernel, k, s, p, cd, st.thin, P.counts, lambda x: ex(x, m))
    chunk_c, t_c = _compile(fn, P.k_draw, P.state, (P.scales, P.extra), P.model)
    log(f"ours: chunk of {cd} draws compiled in {t_c:.1f}s")
    rec = {}

    def chunk(w, s):
        s, d, c, _ = chunk_c(jax.random.fold_in(P.k_draw, w), s, (P.scales, P.extra), P.model)
        return s, (d["sensor"], d["sensor_cov"], c)

    def finish():
        ch = lambda j: np.moveaxis(np.concatenate([np.asarray(o[j]) for o in rec["outs"]]), -1, 0)
        mean, cov = ch(0), ch(1)  # (C, D, n, 2), (C, D, n, 2, 2)
        ph = P.phases
        r = {
            "what": f"localize_robot's sampler (RobotSettings() defaults) for a fixed {mean.shape[1]} draws per "
            f"restart: runner.draw chunks of {cd} with its kernel / extractor / keys from its tuned state; "
            "sensor draws = one draw from each draw's RB conditional (RobotPosterior.from_draws)",
            "compile_s": t_c,
            **_timing(rec["chunk_times"]),
            "setup": {k: ph[k] for k in ("map_s", "laplace_s", "starts_s", "warm_up_s")},
            "setup_compile": ph["setup_compile"],
            "sweeps": mean.shape[1] * st.thin,
        }
        r["tune_s"] = sum(r["setup"].values())
        acc, prop = (sum(np.asarray(o[2][j], np.float64) for o in rec["outs"]) for j in (0, 1))
        rate = acc / np.maximum(prop, 1)  # per site, then the block move (block.counts), pooled over restarts
        r.update(
            acceptance_sites_mean=float(rate[:-1].mean()),
            acceptance_sites_min=float(rate[:-1].min()),
            acceptance_block=float(rate[-1]),
            block_scale=float(np.asarray(P.scales)[-1]),
            density_evals=float(prop.sum()),
        )
        r.update(sensor_stats(_rb_draws(mean, cov, P.seed), r["sample_s"], mean))
        if cd == st.chunk_draws:  # localize_robot's first stop-rule check: the same draws give the same value
            from sensorcal_jax.mcmc.diagnostics import psrf

            r["psrf_first_chunk"] = float(np.nanmax(psrf(mean[:, :cd].reshape(P.C, cd, -1).astype(np.float64))))
        r["total_s"] = r["tune_s"] + t_c + r["sample_s"]
        r["min_ess_per_total_s"] = r["min_ess"] / r["total_s"]
        r["min_ess_per_1000_evals"] = 1000 * r["min_ess"] / r["density_evals"]  # one density per proposal and chain
        log(f"ours: sample {r['sample_s']:.1f}s, min ESS {r['min_ess']:.0f} -> {r['min_ess_per_s']:.3g}/s")
        return r

    return Sampler("ours", _phase(P.cfg["ours_draws"] // cd, P.K, P.state, chunk, rec), finish, rec)


def nuts(P, log, rb: bool) -> Sampler:
    """blackjax NUTS: window_adaptation on chain 0 (its step size and diagonal mass matrix shared by the 4
    vmapped chains, as the pslp bench), burn-in, sampling; on the exact joint density of the whitened increments
    and the sensors (rb=False) or on the RB path density with the sensors drawn from their conditional (rb=True)."""
    import blackjax
    import jax
    import jax.numpy as jnp

    from sensorcal_jax.models import robot as rm

    cfg, C, m, T, d, n = P.cfg, P.C, P.model, P.T, P.d, P.n
    NB, Pw = cfg["nuts_chunk"], T * d
    sdim = 3 if m.kind == "relative_pose" else 2
    inc = lambda z: m.odometry + m.odometry_sd * z[:Pw].reshape(T, d)
    if rb:
        logdens = lambda z: rm.rb_logdensity(inc(z), m)
        z0 = jnp.moveaxis(P.pos0[:T, :d], -1, 0).reshape(C, Pw)
        record = lambda z: rm.sensor_conditional(rm.poses_from_increments(inc(z)), m)[:2]
        density = (
            f"the RB path density (Eq. 7.4) of the {Pw} whitened increments (sensors drawn from their "
            "conditional per draw)"
        )
    else:
        logdens = lambda z: rm.joint_logdensity(inc(z), z[Pw:].reshape(n, sdim), m)
        j = np.asarray(P.joint0)
        z0 = jnp.asarray(
            np.concatenate(
                [np.moveaxis(j[:T, :d], -1, 0).reshape(C, Pw), np.moveaxis(j[T:, :sdim], -1, 0).reshape(C, n * sdim)], 1
            )
        )
        record = lambda z: (z[Pw:].reshape(n, sdim)[:, :2],)
        density = f"the exact joint density (Eq. 7.1) of the {Pw} whitened increments and {n * sdim} sensor coordinates"
    name = "nuts_rb" if rb else "nuts_joint"
    kw, kb, ks = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(P.seed), 3 + rb), 3)
    t0 = time.perf_counter()
    (_, params), _ = blackjax.window_adaptation(blackjax.nuts, logdens).run(kw, z0[0], num_steps=cfg["nuts_warmup"])
    jax.block_until_ready(params)
    t_warm = time.perf_counter() - t0
    kernel = blackjax.nuts(logdens, **params)

    def per_step(s, info):
        return jax.vmap(record)(s.position), info.num_integration_steps, info.is_divergent

    states, chunk_c, t_c, t_burn = nuts_burn_in(kernel, per_step, z0, kb, cfg["nuts_burn"] // NB, C, NB)
    log(
        f"{name}: warmup {t_warm:.1f}s (incl. compile), step {float(params['step_size']):.3g}, chunk compiled in "
        f"{t_c:.1f}s, burn-in {t_burn:.1f}s"
    )
    keys = list(jax.random.split(ks, cfg["nuts_draws"] // NB))
    rec = {}

    def finish():
        outs = rec["outs"]  # per chunk: ((recorded...), leapfrogs, divergent), each (NB, C, ...)
        lf, div = (np.concatenate([np.asarray(o[j]) for o in outs]) for j in (1, 2))
        got = lambda i: np.moveaxis(np.concatenate([np.asarray(o[0][i]) for o in outs]), 1, 0)  # (C, D, ...)
        r = {
            "what": f"blackjax NUTS on {density}, "
            f"window_adaptation on chain 0 ({cfg['nuts_warmup']} steps), parameters shared by {C} vmapped "
            f"chains started at ours' starts, {cfg['nuts_burn']} burn-in steps",
            "warmup_s": t_warm,
            "warmup_includes_compile": True,
            "burn_s": t_burn,
            "tune_s": t_warm + t_burn,
            "compile_s": t_c,
            "step_size": float(params["step_size"]),
            **_timing(rec["chunk_times"]),
            "mean_leapfrog_per_step": float(lf.mean()),
            "divergences": int(div.sum()),
            "gradient_evals": float(lf.sum()),
        }
        r["gradient_evals_per_s"] = r["gradient_evals"] / r["sample_s"]
        if rb:
            mean, cov = got(0), got(1)
            r.update(sensor_stats(_rb_draws(mean, cov, P.seed + 1), r["sample_s"], mean))
        else:
            r.update(sensor_stats(got(0), r["sample_s"]))
        r["total_s"] = r["tune_s"] + t_c + r["sample_s"]
        r["min_ess_per_total_s"] = r["min_ess"] / r["total_s"]
        r["min_ess_per_1000_evals"] = 1000 * r["min_ess"] / r["gradient_evals"]  # leapfrogs over every chain
        log(
            f"{name}: sample {r['sample_s']:.1f}s, {r['mean_leapfrog_per_step']:.1f} lf/step, min ESS "
            f"{r['min_ess']:.0f} -> {r['min_ess_per_s']:.3g}/s, divergences {r['divergences']}"
        )
        return r

    return Sampler(name, _phase(len(keys), P.K, states, lambda w, s: chunk_c(keys[w], s), rec), finish, rec)
