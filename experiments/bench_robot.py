"""Sampler benchmark of thesis Ch.7 (robot-assisted localization): ours vs its NumPy reference and blackjax NUTS.

    python -m experiments.bench_robot [--out DIR] [--seed S] [--quick]

One simulated log (configs/robot/default.yaml's data: 50 steps, 6 sensors, moderate noise, relative-pose
sightings; ``--quick``: 10 steps, 3 sensors and short runs, a smoke test), and

(a) proposals per second of our JAX kernel (``localization.robot.sampler._kernel``, the default: a single-site sweep
    over the whitened increments in shuffled order, then 10 whole-path block moves; the 4 restarts in the trailing
    axis as the sampler runs them; compiled chunks, compile excluded) against the plain NumPy reference of the
    SAME kernel (``localization.robot.sampler_reference.kernel_step``, from the same tuned state, scales and
    Laplace square root; target >= 20x);
(b) min-ESS per second over the sensors' x, y: ``localize_robot``'s sampler with ``RobotSettings()`` for a fixed
    number of draws (its own chunks, keys and extractor from its tuned state; sensor draws are one draw of each
    draw's RB conditional, as ``RobotPosterior``) against blackjax NUTS (window_adaptation on chain 0, shared
    by the 4 vmapped chains, started at our starts) on the exact joint density of the whitened increments and
    the sensors, and on the RB path density (sensors drawn from the conditional); ESS =
    ``mcmc.diagnostics.ess`` (bulk) on (chain, draw, 2 n); per second of sampling (compile excluded), and per
    second of everything (MAP / adaptation / burn-in / compile included);
(c) wall time of ``localize_robot(log, RobotSettings())`` until max PSRF over the sensors' x, y < 1.2, first and
    second call, in fresh processes without and with JAX's persistent compile cache (``_bench_robot_psrf``).

The sampling phases of (a) and (b) run interleaved (round-robin segments), so load from other processes on the
shared machine hits every sampler alike; ``*_robust`` = median chunk time x chunks.  Writes
``DIR/bench_robot.json`` and ``DIR/bench_robot.md`` (the table) and prints the table.
"""

from __future__ import annotations

import json
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as bench_pslp: no BLAS thread oversubscription on 2 cores

import numpy as np

from experiments._bench_common import bench_args, environment, interleave, log_line, wall_and_load
from experiments._bench_robot_psrf import run_variants
from experiments._bench_robot_samplers import jax_kernel, numpy_kernel, nuts, ours, problem
from sensorcal_jax.runs.config import json_default

CONFIGS = {
    "full": dict(
        n_steps=50,
        n_sensors=6,
        segments=8,
        kernel_chunk_sweeps=25,
        kernel_chunks=32,
        numpy_seconds=40.0,
        ours_draws=2000,
        ours_chunk_draws=250,
        nuts_warmup=1000,
        nuts_burn=200,
        nuts_chunk=50,
        nuts_draws=1000,
        nuts_rb=True,
        psrf_variants=("no_cache", "fresh_cache", "warm_cache"),
        psrf_calls=2,
        psrf_timeout=1200,
    ),
    "quick": dict(
        n_steps=10,
        n_sensors=3,
        segments=2,
        kernel_chunk_sweeps=10,
        kernel_chunks=4,
        numpy_seconds=1.0,
        ours_draws=100,
        ours_chunk_draws=50,
        nuts_warmup=100,
        nuts_burn=0,
        nuts_chunk=25,
        nuts_draws=50,
        nuts_rb=False,
        psrf_variants=("fresh_cache",),
        psrf_calls=2,
        psrf_timeout=600,
    ),
}
TARGETS = {"proposals_per_s_vs_numpy_min": 20.0, "psrf_wall_s_max": 60.0}


def _consistency(R) -> dict:
    """Do the samplers see one posterior?  Sensor means vs nuts_joint's in units of the combined MCSE; sd ratios."""
    ref = R["nuts_joint"]
    out = {}
    for nm in ("ours", "nuts_rb"):
        if nm in R:
            z = np.abs(R[nm]["mean"] - ref["mean"]) / np.sqrt(R[nm]["mcse"] ** 2 + ref["mcse"] ** 2)
            ratio = R[nm]["sd"] / ref["sd"]
            out[nm] = {
                "max_mean_diff_over_combined_mcse": float(z.max()),
                "n_coords": int(z.size),
                "sd_ratio_range": [float(ratio.min()), float(ratio.max())],
            }
    return out


def findings(R, c, per_sweep) -> list:
    """What the run's numbers say, as arithmetic on them (cost per evaluation, efficiency per evaluation, the
    compile share of each (c) call)."""
    jk, nk, o = R["jax_kernel"], R["numpy_kernel"], R["ours"]
    out = [
        f"(a) per density evaluation: NumPy loop reference {1e3 * nk['logdensity_s_one_chain']:.3g} ms for one "
        f"chain; the JAX kernel {1e3 * jk['seconds_per_sweep'] / per_sweep:.3g} ms per proposal for all "
        "restarts at once (sweep time / proposals per sweep and restart)"
    ]
    for nm in ("nuts_joint", "nuts_rb"):
        if nm in R and "min_ess_per_1000_evals" in o:
            r = R[nm]
            out.append(
                f"(b) vs {nm}: min ESS per 1000 chain-evaluations {o['min_ess_per_1000_evals']:.3g} (ours, "
                f"density) vs {r['min_ess_per_1000_evals']:.3g} ({nm}, gradient; "
                f"{r['mean_leapfrog_per_step']:.0f} leapfrogs per draw); time per chain-evaluation "
                f"{1e6 * o['sample_s'] / o['density_evals']:.3g} vs "
                f"{1e6 * r['sample_s'] / r['gradient_evals']:.3g} us"
            )
    for v, calls in c.items():
        for cl in calls:
            out.append(
                f"(c) {v} call {cl['call']}: {cl['wall_s']:.1f} s wall ({cl['cpu_s']:.1f} s CPU), of which "
                f"{cl['backend_compile_s']:.1f} s backend compile and {cl['trace_and_lower_s']:.1f} s tracing "
                "+ lowering"
            )
    return out


def summarize(P, R, psrf, cfg, quick, t_start, load_start) -> dict:
    import jax

    a = {
        "jax_proposals_per_s": R["jax_kernel"]["proposals_per_s"],
        "numpy_proposals_per_s": R["numpy_kernel"]["proposals_per_s"],
    }
    a["ratio"] = a["jax_proposals_per_s"] / a["numpy_proposals_per_s"]
    a["ratio_robust"] = R["jax_kernel"]["proposals_per_s_robust"] / R["numpy_kernel"]["proposals_per_s_robust"]
    b = {
        nm: {
            "ours_over_" + nm: R["ours"]["min_ess_per_s"] / R[nm]["min_ess_per_s"],
            "ours_over_" + nm + "_robust": (R["ours"]["min_ess"] / R["ours"]["sample_s_robust"])
            / (R[nm]["min_ess"] / R[nm]["sample_s_robust"]),
            "ours_over_" + nm + "_end_to_end": R["ours"]["min_ess_per_total_s"] / R[nm]["min_ess_per_total_s"],
        }
        for nm in ("nuts_joint", "nuts_rb")
        if nm in R
    }
    c = {
        v: [
            {k: cl[k] for k in ("call", "wall_s", "cpu_s", "converged", "draws_per_restart")}
            | {
                "psrf": cl["psrf_trace"][-1],
                "backend_compile_s": cl["compile"]["backend_compile_s"],
                "trace_and_lower_s": cl["compile"]["trace_s"] + cl["compile"]["lower_s"],
            }
            for cl in r["calls"]
        ]
        for v, r in psrf.items()
    }
    walls = [cl["wall_s"] for calls in c.values() for cl in calls]
    targets = {
        "a_proposals_per_s_vs_numpy_ge_20": {"value": a["ratio"], "met": bool(a["ratio"] >= 20.0)},
        "c_every_call_under_60_s": {
            "value": max(walls),
            "met": bool(max(walls) < 60.0),
            "note": "the issue asks for 'well under a minute'",
        },
    }
    first = [r["calls"][0]["psrf_trace"][0] for r in psrf.values()]
    same = (
        None
        if "psrf_first_chunk" not in R["ours"]
        else {
            "ours_psrf_first_chunk": R["ours"]["psrf_first_chunk"],
            "localize_robot_first_check": first,
            "note": "ours' draws are localize_robot's (same functions, keys, seed): its PSRF over the first chunk "
            "should equal every (c) call's first stop-rule value (float32; separately compiled programs)",
        }
    )
    return {
        "benchmark": "bench_robot",
        "mode": "quick" if quick else "full",
        "seed": P.seed,
        "config": cfg,
        "environment": environment(
            "float32 (JAX), float64 (NumPy reference)",
            persistent_compile_cache_main_process=jax.config.jax_compilation_cache_dir,
            machine_note="2 CPU cores shared with other jobs: absolute times are noisy; ratios come from "
            "interleaved phases of one run",
        ),
        "problem": {
            "n_steps": P.T,
            "n_sensors": P.n,
            "n_sightings": P.log.n_sightings,
            "kind": P.log.kind,
            "noise": "moderate (Table 7.1)",
            "path_coordinates": P.T * P.d,
            "restarts": P.C,
            "proposals_per_sweep_per_restart": P.per_sweep,
        },
        "results": R,
        "a_proposals": a,
        "b_min_ess_per_s": b,
        "c_psrf_wall": psrf,
        "c_summary": c,
        "findings": findings(R, c, P.per_sweep),
        "consistency_vs_nuts_joint": _consistency(R),
        "ours_is_localize_robot": same,
        "targets": targets,
        **wall_and_load(t_start, load_start),
    }


def _f(v, nd=3):
    if v is None:
        return "-"
    a = abs(v)
    return f"{v:.2e}" if a and (a >= 1e5 or a < 1e-2) else (f"{v:.{nd}g}" if a < 1000 else f"{v:.0f}")


def table(out) -> str:
    R, a = out["results"], out["a_proposals"]
    L = ["| (a) kernel | compile s | sample s | sweeps/restart | s/sweep | proposals/s |", "|---|---|---|---|---|---|"]
    for nm in ("jax_kernel", "numpy_kernel"):
        r = R[nm]
        L.append(
            f"| {nm} | {_f(r.get('compile_s'))} | {_f(r['sample_s'])} | {r['sweeps_per_chain']} | "
            f"{_f(r['seconds_per_sweep'])} | {_f(r['proposals_per_s'])} |"
        )
    L += [
        f"\nJAX / NumPy proposals/s: **{a['ratio']:.1f}x** (load-robust {a['ratio_robust']:.1f}x; target >= 20x)\n",
        "| (b) sampler | tune s | compile s | sample s | draws/chain | min ESS | min ESS/s | min ESS/total s | "
        "max split R-hat | min ESS / 1000 evals | ours / this (ESS/s) | ours / this (end to end) |",
        "|---" * 12 + "|",
    ]
    for nm in ("ours", "nuts_joint", "nuts_rb"):
        if nm in R:
            r, b = R[nm], out["b_min_ess_per_s"].get(nm, {})
            cells = (
                [nm]
                + [_f(r[k]) for k in ("tune_s", "compile_s", "sample_s")]
                + [str(r["draws_per_chain"])]
                + [
                    _f(r.get(k))
                    for k in (
                        "min_ess",
                        "min_ess_per_s",
                        "min_ess_per_total_s",
                        "max_split_rhat",
                        "min_ess_per_1000_evals",
                    )
                ]
                + [_f(b.get("ours_over_" + nm)), _f(b.get("ours_over_" + nm + "_end_to_end"))]
            )
            L.append("| " + " | ".join(cells) + " |")
    L += [
        "\n| (c) localize_robot to PSRF < 1.2 | call | wall s | CPU s | of it backend compile s | PSRF | "
        "draws/restart |",
        "|---|---|---|---|---|---|---|",
    ]
    for v, calls in out["c_summary"].items():
        for cl in calls:
            L.append(
                f"| {v} | {cl['call']} | {_f(cl['wall_s'])} | {_f(cl['cpu_s'])} | {_f(cl['backend_compile_s'])} | "
                f"{cl['psrf']:.3f} | {cl['draws_per_restart']} |"
            )
    cons = "; ".join(
        f"{k}: max |mean diff| / MCSE {v['max_mean_diff_over_combined_mcse']:.2f} over "
        f"{v['n_coords']} coords, sd ratio {v['sd_ratio_range'][0]:.2f}-{v['sd_ratio_range'][1]:.2f}"
        for k, v in out["consistency_vs_nuts_joint"].items()
    )
    L += (
        [
            f"\nvs nuts_joint: {cons}",
            "targets: "
            + "; ".join(f"{k} {t['value']:.3g} {'MET' if t['met'] else 'NOT met'}" for k, t in out["targets"].items()),
            "\nfindings:",
        ]
        + [" - " + f for f in out["findings"]]
        + [
            f"\n{out['mode']} run, {out['environment']['cpu_count']} CPU cores shared with other jobs, load average "
            f"{out['load_average_start_end'][0][0]:.1f} at the start, "
            f"{out['load_average_start_end'][1][0]:.1f} at the end"
        ]
    )
    return "\n".join(L)


def run(out_dir: str, seed: int = 0, quick: bool = False, log=print) -> dict:
    t_start, load_start = time.perf_counter(), os.getloadavg()
    cfg = dict(CONFIGS["quick" if quick else "full"])
    P = problem(cfg, seed, log)
    samplers = [ours(P, log), jax_kernel(P, log), numpy_kernel(P, log), nuts(P, log, rb=False)]
    if cfg["nuts_rb"]:
        samplers.append(nuts(P, log, rb=True))
    interleave(samplers, P.K, log)
    R = {s.name: s.finish() for s in samplers}
    psrf = run_variants(cfg, seed, log)
    return summarize(P, R, psrf, cfg, quick, t_start, load_start)


def main(argv=None):
    a = bench_args("bench_robot", __doc__, "10-step log, short runs (a smoke test)", argv)
    out = run(a.out, seed=a.seed, quick=a.quick, log=log_line)
    with open(os.path.join(a.out, "bench_robot.json"), "w") as f:
        json.dump(out, f, indent=1, default=json_default)
    md = table(out)
    with open(os.path.join(a.out, "bench_robot.md"), "w") as f:
        f.write(f"# bench_robot ({out['mode']})\n\n{md}\n")
    print("\n" + md + f"\n\nwrote {a.out}/bench_robot.json and bench_robot.md (total {out['total_wall_s']:.0f}s)")
    return out


if __name__ == "__main__":
    main()
