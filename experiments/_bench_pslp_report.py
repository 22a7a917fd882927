"""Text of ``experiments.bench_pslp``: the protocol, the findings with a run's numbers, the printed table."""

from __future__ import annotations

import numpy as np


def protocol(P) -> dict:
    """How the samplers were run and compared (the JSON's ``protocol``)."""
    cfg, s = P.cfg, P.settings
    return {
        "start": f"every sampler starts chain c at the same point: truth + N(0, {cfg['init_noise']}^2) on "
        "each sensor coordinate (clipped into the box); each then discards its own tuning/burn-in "
        "(the NumPy baseline, which is only timed, continues from ours' tuned states)",
        "ess": "sensorcal_jax.mcmc.diagnostics.ess(method='bulk') on (chain, draw, 80) arrays of the sampling "
        "phase; min over the 80 sensor coordinates; ESS/s uses the sampling-phase time only",
        "timing": "every timed JAX call AOT-compiled first (jit(...).lower(...).compile()); a sampling phase is "
        "a loop of compiled chunks (lax.scan inside), each ended by jax.block_until_ready and timed; "
        f"sample_s = sum of its chunk times. The sampling phases of all samplers are split into {P.K} "
        "segments and run interleaved (round-robin), so load from other processes on the shared "
        "machine hits all samplers alike; sample_s_robust = median chunk time x number of chunks "
        "(ratios_load_robust) as a second check. Compile and tuning times are reported separately",
        "density": "all compared samplers (ours_rw, ours_ring, numpy_*, RMH, NUTS) use the SAME density: the "
        "Ch.6 likelihood with the free nodes' box widened to [-1e4, 1e4] (box effectively removed, "
        "so NUTS gradients are finite); beacons pinned (lower = upper; substituted for RMH / NUTS). "
        "ours_rw_box samples the library's [0, area]^2 box prior (the thesis' posterior) for reference",
        "ours_scale_tuning": f"scale_adaptation(target={s.target_accept}, alpha={s.adapt_rate}, delta=0.05), "
        f"{cfg['tune_windows']} windows x {cfg['tune_window_sweeps']} sweeps, acceptance of "
        f"the random-walk move pooled over chains, then {cfg['burn_sweeps']} burn-in sweeps; "
        "initial scale area/10",
        "numpy_reference": "same posterior and tuned scales as the JAX runs, started from their tuned states; one "
        "sweep of every chain in turn until the time budget is spent; that it reproduces the "
        "JAX sweep from the same random numbers is tested (tests/test_kernel_reference.py)",
        "nuts_adaptation": "blackjax.window_adaptation on chain 0 only; step size and diagonal inverse mass "
        "matrix shared by all chains; warmup time includes blackjax's internal compilation",
        "rmh_tuning": "per-coordinate sigma = f * 2.38/sqrt(d) * sd, sd from a short ours_rw pilot run "
        "(a free diagonal preconditioner for RMH; pilot time charged to RMH tuning), f chosen by "
        "expected squared jump distance per second on short runs from the burned-in states",
    }


def _vmap_finding(results) -> str:
    v, q = results["blackjax_nuts"], results["blackjax_nuts_seq"]
    return (
        f"vmapped blackjax NUTS ran {q['min_ess_per_s'] / v['min_ess_per_s']:.2f}x slower in ESS/s than the same "
        f"kernel run chain by chain ({v['gradient_evals_per_s']:.3g} vs {q['gradient_evals_per_s']:.3g} "
        "gradient evaluations/s): vmap puts the chain axis first (strided neighbour gathers) and every "
        f"vmapped step waits for the longest trajectory (mean {v['mean_leapfrog_per_step']:.1f} leapfrogs per "
        f"chain, mean per-step max over chains {v['mean_over_steps_of_max_leapfrog_across_chains']:.1f})."
    )


def _divergence_finding(results, C) -> str:
    v = results["blackjax_nuts"]
    g = v["divergence_geometry"]
    near = g["median_edge_min_distance_divergent"] < g["q10_edge_min_distance_other"]
    return (
        f"NUTS had {v['divergences']} divergent transitions ({100 * v['divergent_transitions_fraction']:.2f}%, "
        f"in {g['chains_with_divergences']} of {C} chains). Smallest node-pair distance at the ends of the "
        f"trajectory: median {g['median_edge_min_distance_divergent']:.3g} for divergent vs "
        f"{g['median_edge_min_distance_other']:.3g} for other transitions (10% quantile "
        f"{g['q10_edge_min_distance_other']:.3g}); pair {g['most_common_pair_divergent']} (true distance "
        f"{g['true_distance_of_pair']:.2f}) in {100 * g['share_of_divergent_with_that_pair']:.0f}% of divergent vs "
        f"{100 * g['share_of_other_with_that_pair']:.0f}% of other transitions. "
        + (
            "The divergent trajectories run two sensors into each other: the sd = sqrt(d) model has a wall "
            "at d -> 0 (-(r - d)^2 / 2d) that a fixed-step leapfrog crosses badly (a model property, not a bug)."
            if near
            else "The divergences are not explained by near-collisions of sensors; cause not identified here."
        )
    )


def findings(results, consistency, C, width) -> list:
    """What this run shows, in sentences with its numbers."""
    out = [_vmap_finding(results)] if "blackjax_nuts_seq" in results else []
    rr_, rw_ = results["ours_ring"], results["ours_rw"]
    apm = rr_["acceptance_per_move"]
    out.append(
        f"ring_proposal costs {rw_['proposals_per_s'] / rr_['proposals_per_s']:.2f}x more per proposal than the "
        f"plain random walk, and on this unimodal posterior its rotation / reflection / trilateration moves are "
        f"accepted {apm[1]:.3f} / {apm[2]:.3f} / {apm[3] if len(apm) > 3 else float('nan'):.3f} of the time, "
        f"so its min ESS per sweep is {rr_['ess_per_sweep_min'] / rw_['ess_per_sweep_min']:.2f}x that of the "
        f"random walk: net {rw_['min_ess_per_s'] / rr_['min_ess_per_s']:.2f}x lower min-ESS/s (it exists for flip "
        "ambiguities of sparse / early-stage posteriors, which this one does not have; the trilateration jumps "
        "rescue particles stranded in box corners in the beacon-only stage)."
    )
    if "ours_rw_box" in results:
        b_ = results["ours_rw_box"]
        out.append(
            f"the box prior matters for mixing: with the library's [0, {width:g}]^2 box the same random-walk kernel "
            f"has min ESS/sweep {b_['ess_per_sweep_min']:.3g} vs {rw_['ess_per_sweep_min']:.3g} without it "
            f"(sd ratio vs the box-free posterior down to {consistency['ours_rw_box']['sd_ratio_range'][0]:.2f}: "
            "sensors within a few units of the edge are truncated, which also stiffens the network's slow "
            "collective modes). All compared samplers use the box-free density."
        )
    if "divergence_geometry" in results["blackjax_nuts"]:
        out.append(_divergence_finding(results, C))
    L = results["least_squares"]
    out.append(
        f"multi-start least squares from uniform random starts lands in local minima (best of "
        f"{len(L['rmse_per_start'])}: RMSE {L['rmse']:.2f}, {L['n_starts_reaching_best']} start(s) at the best "
        f"cost); started from beacon trilateration it reaches RMSE {L['beacon_trilateration_init']['rmse']:.3f}, "
        f"the same minimum as when started at the truth ({L['rmse_started_at_truth']:.3f}); CRLB RMSE "
        f"{results['crlb']['rmse']:.3f}."
    )
    return out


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


def _method_rows(R, methods):
    cols = [
        "method",
        "tune s",
        "sample s",
        "draws/ch",
        "min ESS",
        "minESS/s",
        "prop/s",
        "accept",
        "x(b) prop/s",
        "x(c) ESS/s",
        "x(d) ESS/s",
        "x(d') ESS/s",
    ]
    rows = []
    for nm in (m for m in methods if m in R):
        r = R[nm]
        ess_s = r.get("min_ess_per_s")
        rows.append(
            [
                nm,
                _fmt(r.get("tune_s")),
                _fmt(r["sample_s"]),
                str(r.get("draws_per_chain", r.get("sweeps_per_chain", "-"))),
                _fmt(r.get("min_ess")),
                _fmt(ess_s) if ess_s is not None else f"({_fmt(r['implied_min_ess_per_s'])})",
                _fmt(r.get("proposals_per_s")),
                _fmt(r.get("acceptance"), 2),
                _fmt(r["proposals_per_s_vs_numpy"]),
                _fmt(r["min_ess_per_s_vs_rmh"]),
                _fmt(r["min_ess_per_s_vs_nuts"]),
                _fmt(r["min_ess_per_s_vs_nuts_seq"]),
            ]
        )
    w = [max(len(c), *(len(row[i]) for row in rows)) for i, c in enumerate(cols)]
    line = lambda vals: "  ".join(v.rjust(w[i]) if i else v.ljust(w[i]) for i, v in enumerate(vals))
    return [line(cols), line(["-" * x for x in w])] + [line(r) for r in rows]


def table(out: dict, methods) -> str:
    """The printed report: one row per sampler, least squares, targets, load-robust ratios, findings."""
    R = out["results"]
    L = R["least_squares"]
    s = (
        _method_rows(R, methods)
        + [
            "",
            f"least squares ({len(L['rmse_per_start'])} random starts): RMSE {L['rmse']:.3f} in {L['runtime_s']:.2f}s "
            f"({L['n_starts_reaching_best']} starts reached the best cost); started at the truth: RMSE "
            f"{L['rmse_started_at_truth']:.3f}; from beacon trilateration: RMSE "
            f"{L['beacon_trilateration_init']['rmse']:.3f} in {L['beacon_trilateration_init']['runtime_s']:.2f}s",
            "posterior-mean RMSE: "
            + ", ".join(f"{k} {v:.3f}" for k, v in R["posterior_mean_rmse"].items())
            + f"; CRLB RMSE {R['crlb']['rmse']:.3f}",
            "(b) rows: ESS/s in parentheses is implied (the JAX run's ESS per sweep x NumPy sweeps/s); "
            "x(b) for ours_ring is vs numpy_ring; RMH prop/s counts joint 80-d moves; "
            "(d') = blackjax_nuts_seq, the same NUTS run chain by chain without vmap; "
            "ours_rw_box samples a different (box-truncated) posterior",
            "targets: "
            + "; ".join(
                f"{nm}: "
                + ", ".join(
                    f"{k.split('_vs_')[1]} {v['value']:.3g} {'MET' if v['met'] else 'NOT met'}" for k, v in t.items()
                )
                for nm, t in out["targets"].items()
            ),
            "",
            "load-robust ratios (median chunk time x chunks): "
            + "; ".join(
                f"{nm}: "
                + ", ".join(
                    f"{k.replace('min_ess_per_s_', 'ESS/s ').replace('proposals_per_s_', 'prop/s ')} {v:.3g}"
                    for k, v in d.items()
                )
                for nm, d in out["ratios_load_robust"].items()
            ),
            "",
            "findings:",
        ]
        + [" - " + f for f in out["findings"]]
    )
    return "\n".join(s)
