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
    looped over chains and sweeps), same posterior, same tuned scales (its
    exactness against the JAX sweep is tested in tests/test_kernel_reference.py);
(c) blackjax random-walk Metropolis on the joint 80-d density
    (``blackjax.normal_random_walk``), 50 chains vmapped, per-coordinate step
    f * 2.38 / sqrt(80) * posterior sd (pilot sd from a short run of (a)), f picked
    from a small grid by expected squared jump distance per second;
(d) blackjax NUTS, ``window_adaptation`` on ONE chain (chain 0), its step size and
    diagonal inverse mass matrix shared by all 50 vmapped chains; also (d') the
    same kernel run chain by chain without vmap (not a stated target; faster here);
(e) multi-start weighted least squares (``localization.least_squares_localize``),
    plus the posterior-mean RMSE of (a) and the CRLB RMSE.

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

import json
import os
import time

# single-threaded BLAS: on the shared 2-core machine a multi-threaded OpenBLAS made the least-squares
# SVDs ~10x slower (thread oversubscription); the NumPy kernel's O(N) vector ops do not use BLAS threads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from experiments._bench_common import bench_args, environment, interleave, log_line, wall_and_load
from experiments._bench_pslp_nuts import nuts, nuts_sequential
from experiments._bench_pslp_report import findings, protocol, table
from experiments._bench_pslp_samplers import numpy_reference, ours, ours_variants, posterior, rmh

METHODS = (
    "ours_rw",
    "ours_ring",
    "ours_rw_box",
    "numpy_rw",
    "numpy_ring",
    "blackjax_rmh",
    "blackjax_nuts",
    "blackjax_nuts_seq",
)

CONFIGS = {
    "full": dict(
        n_chains=50,
        order="systematic",
        init_noise=1.0,
        segments=10,
        tune_windows=20,
        tune_window_sweeps=10,
        burn_sweeps=50,
        sweeps=3000,
        box_variant=True,
        numpy_seconds=5.0,
        numpy_ring_seconds=3.0,
        rmh_pilot_sweeps=500,
        rmh_grid=(0.5, 0.75, 1.0),
        rmh_grid_steps=2000,
        rmh_burn=1000,
        rmh_steps=30000,
        rmh_thin=10,
        rmh_chunk_draws=50,
        nuts_warmup=1000,
        nuts_burn=100,
        nuts_draws=300,
        nuts_chunk=25,
        nuts_sequential=True,
        lsq_starts=10,
    ),
    "quick": dict(
        n_chains=50,
        order="systematic",
        init_noise=1.0,
        segments=4,
        tune_windows=10,
        tune_window_sweeps=10,
        burn_sweeps=20,
        sweeps=200,
        box_variant=False,
        numpy_seconds=0.5,
        numpy_ring_seconds=0.3,
        rmh_pilot_sweeps=100,
        rmh_grid=(0.75,),
        rmh_grid_steps=500,
        rmh_burn=500,
        rmh_steps=1000,
        rmh_thin=5,
        rmh_chunk_draws=100,
        nuts_warmup=100,
        nuts_burn=0,
        nuts_draws=50,
        nuts_chunk=25,
        nuts_sequential=False,
        lsq_starts=2,
    ),
}


# ---------------------------------------------------------------------------
# (e) weighted least squares; CRLB
# ---------------------------------------------------------------------------


def least_squares(P, log) -> dict:
    """Multi-start weighted least squares from uniform starts, from beacon trilateration, from the truth."""
    from sensorcal_jax.localization.range.baselines import least_squares_localize
    from sensorcal_jax.localization.range.metrics import crlb
    from sensorcal_jax.models.range import observation_weights

    fit = least_squares_localize(P.prob, P.model, n_starts=P.cfg["lsq_starts"], seed=P.seed + 3)
    tri = least_squares_localize(P.prob, P.model, init="beacons")
    at_truth = least_squares_localize(P.prob, P.model, init=P.truth[None])
    s = fit.summary()
    lsq = {
        "what": f"localization.least_squares_localize: scipy.optimize.least_squares (method='lm', analytic "
        f"Jacobian), {P.cfg['lsq_starts']} starts uniform in the area, residuals (r - d)/sqrt(d) over every "
        "reading that counts; lowest cost kept",
        "runtime_s": s["runtime_s"],
        "rmse": s["rmse"],
        "best_cost": s["cost"],
        "rmse_per_start": s["rmse_per_start"],
        "cost_per_start": s["cost_per_start"],
        "nfev_per_start": s["nfev_per_start"],
        "n_starts_reaching_best": s["n_starts_reaching_best"],
        "rmse_started_at_truth": at_truth.rmse(),
        "cost_started_at_truth": at_truth.cost,
        "beacon_trilateration_init": {
            "runtime_s": tri.runtime_s,
            "rmse_init": tri.rmse(tri.starts[0]),
            "rmse": tri.rmse(),
            "cost": tri.cost,
        },
    }
    cr = crlb(P.truth, np.flatnonzero(P.pp.fixed), observation_weights(P.prob.ranges, P.prob.directional), P.model)
    log(f"least squares: {lsq['runtime_s']:.2f}s, RMSE {lsq['rmse']:.3f}; CRLB RMSE {cr['rmse']:.3f}")
    return {"least_squares": lsq, "crlb": {"rmse": float(cr["rmse"]), "identifiable": bool(cr["identifiable"])}}


# ---------------------------------------------------------------------------
# summary: ratios, consistency, targets
# ---------------------------------------------------------------------------


def _ratios(results):
    """Speed-up ratios of every method (in place) and the load-robust ones of ours."""
    for nm, src in (("numpy_rw", "ours_rw"), ("numpy_ring", "ours_ring")):
        r = results[nm]
        # same kernel, same scales: the ESS per sweep is that of the JAX run (pooled over the C chains;
        # NumPy did sweeps_per_chain sweeps of every chain)
        per_sweep = results[src]["ess_per_sweep_min"] * r["sweeps_per_chain"]
        r["implied_min_ess_per_s"] = per_sweep / r["sample_s"]
        r["implied_min_ess_per_s_robust"] = per_sweep / r["sample_s_robust"]
    present = [nm for nm in METHODS if nm in results]
    for nm in present:
        if "min_ess" in results[nm]:
            results[nm]["min_ess_per_s_robust"] = results[nm]["min_ess"] / results[nm]["sample_s_robust"]
    seq = results.get("blackjax_nuts_seq", {})
    robust = {}
    for nm in present:
        r, nb = results[nm], results["numpy_ring" if nm.endswith("ring") else "numpy_rw"]
        pps, es = r.get("proposals_per_s"), r.get("min_ess_per_s", r.get("implied_min_ess_per_s"))
        r["proposals_per_s_vs_numpy"] = None if pps is None else pps / nb["proposals_per_s"]
        r["min_ess_per_s_vs_numpy_implied"] = es / nb["implied_min_ess_per_s"]
        r["min_ess_per_s_vs_rmh"] = es / results["blackjax_rmh"]["min_ess_per_s"]
        r["min_ess_per_s_vs_nuts"] = es / results["blackjax_nuts"]["min_ess_per_s"]
        r["min_ess_per_s_vs_nuts_seq"] = es / seq["min_ess_per_s"] if seq else None
        if nm.startswith("ours"):
            er = r["min_ess_per_s_robust"]
            robust[nm] = {
                "proposals_per_s_vs_numpy": r["proposals_per_s_robust"] / nb["proposals_per_s_robust"],
                "min_ess_per_s_vs_rmh": er / results["blackjax_rmh"]["min_ess_per_s_robust"],
                "min_ess_per_s_vs_nuts": er / results["blackjax_nuts"]["min_ess_per_s_robust"],
            }
            if seq:
                robust[nm]["min_ess_per_s_vs_nuts_seq"] = er / seq["min_ess_per_s_robust"]
    return robust


def _consistency(results):
    """Do all samplers see the same posterior?  |mean difference| / sd and sd ratios vs NUTS, per coordinate."""
    ref_mean, ref_sd = results["blackjax_nuts"]["mean_free"].reshape(-1), results["blackjax_nuts"]["sd_free"]
    return {
        nm: {
            "max_abs_mean_diff_over_sd": float(
                np.max(np.abs(results[nm]["mean_free"].reshape(-1) - ref_mean) / ref_sd)
            ),
            "sd_ratio_range": [
                float(np.min(results[nm]["sd_free"] / ref_sd)),
                float(np.max(results[nm]["sd_free"] / ref_sd)),
            ],
        }
        for nm in ("ours_rw", "ours_ring", "ours_rw_box", "blackjax_rmh", "blackjax_nuts_seq")
        if nm in results
    }


def _targets(results):
    targets = {}
    for nm in ("ours_rw", "ours_ring"):
        r = results[nm]
        t = {
            f"{k}_ge_{lim:g}": {"value": r[k], "met": bool(r[k] >= lim)}
            for k, lim in (("proposals_per_s_vs_numpy", 30), ("min_ess_per_s_vs_rmh", 5), ("min_ess_per_s_vs_nuts", 1))
        }
        if r["min_ess_per_s_vs_nuts_seq"] is not None:
            t["extra_min_ess_per_s_vs_nuts_seq_ge_1"] = {
                "value": r["min_ess_per_s_vs_nuts_seq"],
                "met": bool(r["min_ess_per_s_vs_nuts_seq"] >= 1),
                "note": "not a stated target: NUTS run chain by chain without vmap (faster on this CPU)",
            }
        targets[nm] = t
    return targets


def summarize(P, results, quick, t_interleaved, t_start, load_start) -> dict:
    """The JSON document: configuration, environment, problem, protocol, results, ratios, findings, targets."""

    from sensorcal_jax.models.range import observation_weights

    results["posterior_mean_rmse"] = {
        nm: results[nm]["posterior_mean_rmse"]
        for nm in ("ours_rw", "ours_ring", "ours_rw_box", "blackjax_rmh", "blackjax_nuts")
        if nm in results
    }
    robust = _ratios(results)
    consistency = _consistency(results)
    wobs = observation_weights(P.prob.ranges, P.prob.directional) > 0
    cfg = {k: v for k, v in P.cfg.items() if k != "mode"}
    return {
        "benchmark": "bench_pslp",
        "mode": "quick" if quick else "full",
        "seed": P.seed,
        "config": cfg,
        "environment": environment(
            "float32 (JAX), float64 (NumPy / scipy)",
            scipy=True,
            devices=True,
            OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS"),
        ),
        "problem": {
            "figure": "thesis Fig. 6.3 posterior",
            "n_beacons": 4,
            "n_sensors": int(P.nf),
            "area": P.width,
            "sensing_range": None,
            "directional": True,
            "model": "gaussian_sqrt (sd = sqrt(d))",
            "free_coordinates": int(P.dim),
            "readings": int(wobs.sum()),
            "censored_readings": int(np.sum(wobs & (P.prob.ranges <= 0))),
            "terms": list(P.terms),
        },
        "protocol": protocol(P),
        "results": results,
        "consistency_vs_nuts": consistency,
        "findings": findings(results, consistency, P.C, P.width),
        "ratios_load_robust": robust,
        "targets": _targets(results),
        "interleaved_sampling_wall_s": t_interleaved,
        **wall_and_load(t_start, load_start),
    }


# ---------------------------------------------------------------------------
# the benchmark
# ---------------------------------------------------------------------------


def run(out_dir: str, seed: int = 0, quick: bool = False, log=print) -> dict:
    """Set every sampler up, run their sampling phases interleaved, then least squares and the summary."""
    t_start, load_start = time.perf_counter(), os.getloadavg()
    cfg = dict(CONFIGS["quick" if quick else "full"], mode="quick" if quick else "full")
    P = posterior(seed, cfg, log)
    samplers = [ours(P, *v, log=log) for v in ours_variants(P)]
    samplers += [
        numpy_reference(P, "numpy_rw", samplers[0], 0.0, 0.0, 0.0, cfg["numpy_seconds"]),
        numpy_reference(P, "numpy_ring", samplers[1], 0.1, 0.1, 0.1, cfg["numpy_ring_seconds"]),
        rmh(P, samplers[0], log),
        nuts(P, log),
    ]
    if cfg["nuts_sequential"]:
        samplers.append(nuts_sequential(P, samplers[-1], log))
    t0 = time.perf_counter()
    interleave(samplers, P.K, log)
    t_interleaved = time.perf_counter() - t0
    log(f"sampling done in {t_interleaved:.1f}s (all samplers)")
    results = {s.name: s.finish() for s in samplers}
    results.update(least_squares(P, log))
    return summarize(P, results, quick, t_interleaved, t_start, load_start)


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


def main(argv=None):
    a = bench_args("bench_pslp", __doc__, "short chains (< 2 min)", argv)
    out = run(a.out, seed=a.seed, quick=a.quick, log=log_line)
    path = os.path.join(a.out, "bench_pslp.json")
    with open(path, "w") as f:
        json.dump(_jsonable(out), f, indent=2)
    print("\n" + table(out, METHODS) + f"\n\nwrote {path} (total {out['total_wall_s']:.0f}s)")
    return out


if __name__ == "__main__":
    main()
