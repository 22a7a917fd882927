"""The ordering driver's warm-start mode (Ch.8 §2): the Ch.3 MCEM from a uniform start and from the ordering-only
estimate, on the sets of a Level-One and a Level-Two topology config (``warm_start:`` in an ordering config)."""

from __future__ import annotations

import numpy as np

from sensorcal_jax.runs.config import ConfigError

__all__ = ["run_warm", "report_warm"]


def _topology_cfg(path, trials=None):
    import experiments.topology as T
    from sensorcal_jax.runs.config import load_config

    raw = load_config(path)
    if trials is not None:
        raw["trials"] = min(int(trials), int(raw.get("trials", 1)))
    return T, T.resolve_config(raw)


def run_warm(cfg, progress):
    """Both starts on every set of the Level-One config (its N and ln SSL) and on the first
    ``level_two_trials`` sets of the Level-Two config (its grid)."""
    from sensorcal_jax.topology.ordering.warm_start import compare_level_one, compare_level_two, paired

    ws, out = cfg["warm_start"], {}
    if ws["level_one_config"]:
        T, tc = _topology_cfg(ws["level_one_config"], ws["level_one_trials"])
        inf = tc["inference"]
        if inf["n_agents"] is None or inf["ln_ssl"] is None:
            raise ConfigError(
                f"config: warm_start.level_one_config {ws['level_one_config']!r} must give "
                f"inference.n_agents and inference.ln_ssl"
            )
        settings = T.mcem_settings(inf)
        ev0, g0, _ = T._world(tc, 0)
        from sensorcal_jax.topology import infer_topology

        infer_topology(ev0, int(inf["n_agents"]), float(inf["ln_ssl"]), settings, tc["seed"], max_iter=1)  # compile
        rows = []
        for t in range(tc["trials"]):
            ev, g, _ = (ev0, g0, None) if t == 0 else T._world(tc, t)
            rows.append(compare_level_one(ev, int(inf["n_agents"]), float(inf["ln_ssl"]), settings, tc["seed"] + t, g))
            if progress:
                c, w, d = rows[-1]["cold"], rows[-1]["warm"], rows[-1]["warm_delays"]
                print(
                    f"  level one trial {t}: iterations {c['n_iterations']} / {w['n_iterations']} / "
                    f"{d['n_iterations']}, {c['wall_time_s']:.1f} / {w['wall_time_s']:.1f} / "
                    f"{d['wall_time_s']:.1f} s, "
                    f"Hamming {c['hamming_edges']} / {w['hamming_edges']} / {d['hamming_edges']} "
                    f"(uniform / ordering A / A + delays)",
                    flush=True,
                )
        agg = {}
        for start in ("warm", "warm_delays"):
            a = {
                k: paired([r["cold"][k] for r in rows], [r[start][k] for r in rows])
                for k in (
                    "n_iterations",
                    "proposals",
                    "total_sweeps",
                    "wall_time_s",
                    "hamming_edges",
                    "err_a",
                    "iterations_to_final_graph",
                )
            }
            both = [r for r in rows if r["cold"]["first_true_iteration"] and r[start]["first_true_iteration"]]
            a["first_true_iteration"] = (
                paired(
                    [r["cold"]["first_true_iteration"] for r in both], [r[start]["first_true_iteration"] for r in both]
                )
                if both
                else None
            )
            a["first_true_iteration_sets"] = len(both)
            a["hamming_no_worse_fraction"] = float(
                np.mean([r[start]["hamming_edges"] <= r["cold"]["hamming_edges"] for r in rows])
            )
            a["converged"] = int(sum(r[start]["converged"] for r in rows))
            agg[start] = a
        agg["cold_converged"] = int(sum(r["cold"]["converged"] for r in rows))
        out["level_one"] = {"config": ws["level_one_config"], "trials": len(rows), "aggregate": agg, "per_trial": rows}
    if ws["level_two_config"]:
        T, tc = _topology_cfg(ws["level_two_config"], ws["level_two_trials"])
        inf = tc["inference"]
        settings = T.mcem_settings(inf)
        shaping = {k: inf[k] for k in T._LEVEL_TWO_KEYS}
        rows = []
        for t in range(tc["trials"]):
            ev, g, _ = T._world(tc, t)
            if t == 0:  # compile every N's programs first, so that neither start pays for it
                from sensorcal_jax.topology import level_two

                level_two(
                    ev,
                    inf["n_agents_grid"],
                    [float(v) for v in inf["ln_ssl_grid"]][:1],
                    settings,
                    tc["seed"],
                    max_iter=1,
                    keep_results=False,
                )
            rows.append(
                compare_level_two(
                    ev,
                    inf["n_agents_grid"],
                    [float(v) for v in inf["ln_ssl_grid"]],
                    settings,
                    tc["seed"] + t,
                    g,
                    **shaping,
                )
            )
        out["level_two"] = {"config": ws["level_two_config"], "trials": len(rows), "per_trial": rows}
    return out


def report_warm(ws: dict) -> None:
    """Print the warm-start summary (``summary["warm_start"]``)."""
    if "level_one" in ws:
        for start, label in (("warm", "ordering A"), ("warm_delays", "ordering A + delays")):
            a = ws["level_one"]["aggregate"][start]
            for k in (
                "n_iterations",
                "iterations_to_final_graph",
                "first_true_iteration",
                "proposals",
                "wall_time_s",
                "hamming_edges",
            ):
                if a.get(k) is None:
                    continue
                print(
                    f"  level one {k}: uniform {a[k]['cold_mean']:.4g}, {label} {a[k]['warm_mean']:.4g} "
                    f"(paired diff {a[k]['diff_mean']:.4g} +- {a[k]['diff_se']:.2g})"
                )
            print(f"  {label}: Hamming no worse on {a['hamming_no_worse_fraction']:.0%} of the sets")
    for t, r in enumerate(ws.get("level_two", {}).get("per_trial", [])):
        for name in ("cold", "warm", "warm_delays"):
            x = r[name]
            print(
                f"  level two set {t} {name}: {x['total_iterations']} iterations, {x['total_proposals']} proposals, "
                f"{x['wall_time_s']:.1f} s, best N {x['best_n_agents']} ln SSL {x['best_ln_ssl']:g}, "
                f"Hamming {x['best'].get('hamming_edges')}"
            )
