"""blackjax NUTS for ``experiments.bench_pslp``: adapted on chain 0, chains vmapped; and the same chain by chain."""

from __future__ import annotations

import time

import numpy as np

from experiments._bench_pslp_samplers import logdens_fn
from experiments._bench_sampler import Sampler, _compile, _draw_stats, _phase, _timing, nuts_burn_in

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

    def record(s, info):
        return (
            s.position,
            info.num_integration_steps,
            info.acceptance_rate,
            info.is_divergent,
            info.trajectory_leftmost_state.position,
            info.trajectory_rightmost_state.position,
        )

    states, chunk_c, t_c, t_burn = nuts_burn_in(kernel, record, z0, kb, cfg["nuts_burn"] // NB, C, NB)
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
