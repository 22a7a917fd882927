"""One trial of each Ch.5 experiment, and the table rows over many trials (Figs. 5.6-5.12, Tables 5.1-5.3).

A trial is a plain dict ``p`` (picklable, so trials can run in worker
processes): ``seed``, ``trial``, ``n_nodes`` and ``edge_ratio`` (or
``world_file``), ``strategy`` (``{"name", "p"}``), ``run`` (``until``,
``steps``, ``max_steps``), the search settings of the experiment, and an
optional ``key`` (the cell it belongs to) that is copied into the record.

Seeds (common random numbers): trial ``t`` of a world with ``n`` nodes and
edge ratio ``q`` uses world seed ``[seed, n, round(1000 q), t]`` and walk seed
``[seed, n, round(1000 q), t, 1]``, so every strategy and N sees the same
worlds and starts; a ``world_file`` is walked with ``[seed, t, 1]``.
"""

from __future__ import annotations

import numpy as np

from .isomorphism import WorldMatcher
from .result import evaluate, infer_map, wilson_interval
from .search import run_search, unbounded_search
from .strategies import explore, make_strategy
from .world import load_world, random_world

__all__ = [
    "trial_seeds",
    "trial_world",
    "single_trial",
    "sweep_trial",
    "dst_vs_beam_trial",
    "doubling_trial",
    "tree_growth_trial",
    "cover_time_trial",
    "TRIALS",
    "aggregate_trials",
    "solved_row",
    "dst_row",
    "doubling_row",
    "tree_growth_row",
    "cover_time_row",
]

SEARCH_ARGS = ("n", "gamma", "c", "max_models", "planar", "n_start", "n_max")


def trial_seeds(seed, n_nodes, ratio, trial):
    """(world seed, walk seed) of a random-world trial (module docstring)."""
    q = int(round(1000 * float(ratio)))
    return [seed, int(n_nodes), q, int(trial)], [seed, int(n_nodes), q, int(trial), 1]


def trial_world(p):
    """Trial ``p``'s world and the walk's Generator."""
    if p.get("world_file") is not None:
        return load_world(p["world_file"]), np.random.default_rng([p["seed"], p["trial"], 1])
    wseed, xseed = trial_seeds(p["seed"], p["n_nodes"], p["edge_ratio"], p["trial"])
    world = random_world(int(p["n_nodes"]), float(p["edge_ratio"]), rng=np.random.default_rng(wseed))
    return world, np.random.default_rng(xseed)


def _strategy(p):
    return make_strategy(p["strategy"]["name"], p["strategy"].get("p"))


def _explore(p, run):
    world, rng = trial_world(p)
    return explore(world, _strategy(p), rng=rng, until=run["until"], steps=run["steps"], max_steps=run["max_steps"])


def _infer(p, method, track_truth=False, **search):
    world, rng = trial_world(p)
    run = p["run"]
    return infer_map(
        world,
        _strategy(p),
        rng=rng,
        method=method,
        until=run["until"],
        steps=run["steps"],
        max_steps=run["max_steps"],
        track_truth=track_truth,
        **search,
    )


def _rec(p, **fields):
    return {"key": p.get("key"), "trial": p["trial"], **fields}


def single_trial(p):
    """``p["search"]`` (method and settings) with the truth tracked; returns (summary dict, MappingResult or
    None: kept when ``p["keep"]``)."""
    s = p["search"]
    mr = _infer(p, s["method"], track_truth=True, **{k: s[k] for k in SEARCH_ARGS})
    summ = mr.summary()
    summ["trial"] = p["trial"]
    summ["search_wall_s"] = mr.search_s
    return summ, (mr if p.get("keep") else None)


def sweep_trial(p):
    """Beam search with N = ``p["n"]`` (``p["planar"]``): solved, rank, cover time, memory."""
    mr = _infer(p, "beam", n=p["n"], planar=p["planar"])
    ex, res = mr.exploration, mr.search
    return _rec(
        p,
        solved=mr.solved,
        true_rank=mr.true_rank,
        coverage_step=ex.coverage_step,
        n_steps=ex.n_steps,
        max_models=res.max_models,
        died_step=res.died_step,
        runtime_s=res.runtime_s,
    )


def dst_vs_beam_trial(p):
    """Table 5.1: DST (``p["search"]``'s gamma, c, max_models) first, then the weighted search on the same trace
    with N = DST's memory."""
    s = p["search"]
    mr = _infer(p, "dst", gamma=s["gamma"], c=s["c"], max_models=s["max_models"], planar=s["planar"])
    d = mr.search
    b = run_search(*mr.exploration.trace, "beam", n=d.max_models, planar=s["planar"])
    beam_ok = evaluate(b.models, WorldMatcher(mr.exploration.world))[1] is not None
    return _rec(
        p,
        coverage_step=mr.exploration.coverage_step,
        dst_memory=d.max_models,
        dst_aborted=d.aborted_step is not None,
        dst_solved=mr.solved,
        dst_runtime_s=d.runtime_s,
        beam_n=d.max_models,
        beam_solved=beam_ok,
        beam_runtime_s=b.runtime_s,
    )


def doubling_trial(p):
    """Table 5.3: doubling N (``p["search"]``'s n_start, n_max); effort = N x |O| when solved."""
    s = p["search"]
    mr = _infer(p, "doubling", n_start=s["n_start"], n_max=s["n_max"], planar=s["planar"])
    ex, att = mr.exploration, mr.search.extra["doubling_attempts"]
    return _rec(
        p,
        solved=mr.solved,
        n_used=mr.search.extra["n_used"],
        coverage_step=ex.coverage_step,
        n_steps=ex.n_steps,
        effort=att[-1]["n"] * ex.n_steps if mr.solved else None,
        runtime_s=mr.search.runtime_s,
        attempts=len(att),
    )


def tree_growth_trial(p):
    """Table 5.2: the un-pruned tree, in generation order, until it holds ``p["search"]["stop_at"]`` models."""
    ex = _explore(p, dict(p["run"], until="steps", steps=p["run"]["max_steps"]))
    k = p["search"]["stop_at"]
    res = unbounded_search(*ex.trace, max_models=None, stop_at=k, planar=p["search"]["planar"], ranked=False)
    t = res.stopped_step if res.stopped_step is not None else ex.n_steps
    cov = len(set(ex.vertices[: t + 1]))
    # Table 5.2's "first 1000 hypotheses generated": the first stop_at models, in generation order, of the first
    # level of the un-pruned tree that holds at least stop_at models
    sz = np.array([m.nv for m in res.models[:k]], float)
    return _rec(
        p,
        step=t,
        reached=res.stopped_step is not None,
        n_models=len(res.models),
        node_coverage=cov,
        mean_size=float(sz.mean()),
        normalized_size=float(sz.mean() / cov),
        sizes=[int(x) for x in sz],
        runtime_s=res.runtime_s,
    )


def cover_time_trial(p):
    """Fig. 5.12: steps to edge (and node) coverage; no search."""
    ex = _explore(p, dict(p["run"], until="coverage"))
    return _rec(p, coverage_step=ex.coverage_step, node_coverage_step=ex.node_coverage_step)


TRIALS = {
    "single": single_trial,
    "cell": sweep_trial,
    "dst_vs_beam": dst_vs_beam_trial,
    "doubling": doubling_trial,
    "tree_growth": tree_growth_trial,
    "cover_time": cover_time_trial,
}


# ---- rows over trials -------------------------------------------------------------------------------------------
def _mean(v):
    return float(np.mean(v)) if len(v) else None


def aggregate_trials(summaries):
    """Over ``single_trial`` summaries: solved (Wilson 95%), rank one, cover time, memory, runtimes."""
    k = sum(s["solved"] for s in summaries)
    rt = np.array([s["runtime_s"] for s in summaries])
    return {
        "n_trials": len(summaries),
        "solved": k,
        "solved_fraction": k / len(summaries),
        "solved_ci95": wilson_interval(k, len(summaries)),
        "rank_one": sum(1 for s in summaries if s["true_rank"] == 1),
        "mean_coverage_step": _mean([s["coverage_step"] for s in summaries if s["coverage_step"] is not None]),
        "mean_max_models": float(np.mean([s["max_models"] for s in summaries])),
        "runtime_s_mean": float(rt.mean()),
        "runtime_s_max": float(rt.max()),
        "runtime_s_total": float(rt.sum()),
    }


def solved_row(rr):
    """Over ``sweep_trial`` records: solved (Wilson 95%), rank one, cover time, memory, runtimes."""
    k = sum(r["solved"] for r in rr)
    cov = [r["coverage_step"] for r in rr if r["coverage_step"] is not None]
    return dict(
        trials=len(rr),
        solved=k,
        fraction=k / len(rr),
        ci95=wilson_interval(k, len(rr)),
        rank_one=sum(1 for r in rr if r["true_rank"] == 1),
        covered=len(cov),
        mean_coverage_step=_mean(cov),
        mean_max_models=float(np.mean([r["max_models"] for r in rr])),
        runtime_s_total=float(sum(r["runtime_s"] for r in rr)),
        runtime_s_mean=float(np.mean([r["runtime_s"] for r in rr])),
    )


def dst_row(x, rr):
    """Table 5.1 row over ``dst_vs_beam_trial`` records: DST memory, solved by each, discordant pairs."""
    mem = np.array([r["dst_memory"] for r in rr], float)
    return {
        "edge_ratio": x,
        "trials": len(rr),
        "dst_memory_mean": float(mem.mean()),
        "dst_memory_median": float(np.median(mem)),
        "dst_memory_max": int(mem.max()),
        "dst_aborted": sum(r["dst_aborted"] for r in rr),
        "dst_solved": sum(r["dst_solved"] for r in rr),
        "beam_solved": sum(r["beam_solved"] for r in rr),
        "dst_only": sum(r["dst_solved"] and not r["beam_solved"] for r in rr),
        "beam_only": sum(r["beam_solved"] and not r["dst_solved"] for r in rr),
        "dst_runtime_s": float(sum(r["dst_runtime_s"] for r in rr)),
        "beam_runtime_s": float(sum(r["beam_runtime_s"] for r in rr)),
    }


def doubling_row(x, by, labels, trials):
    """Table 5.3 row: ``by[label][trial]`` = ``doubling_trial`` record; effort over the trials solved by all."""
    both = [t for t in range(trials) if all(by[l][t]["solved"] for l in labels)]
    row = {"edge_ratio": x, "trials": trials, "solved_by_all": len(both)}
    for l in labels:
        rr = list(by[l].values())
        row[l] = {
            "solved": sum(r["solved"] for r in rr),
            "mean_effort_common": _mean([by[l][t]["effort"] for t in both]),
            "mean_n_common": _mean([by[l][t]["n_used"] for t in both]),
            "mean_cover_time": float(np.mean([r["n_steps"] for r in rr])),
            "runtime_s_total": float(sum(r["runtime_s"] for r in rr)),
        }
    return row


def tree_growth_row(label, rr, trials):
    """Table 5.2 row over the ``tree_growth_trial`` records that reached ``stop_at``: mean and sd."""
    out = {"strategy": label, "trials": trials, "reached": len(rr)}
    for key in ("node_coverage", "normalized_size"):
        v = np.array([r[key] for r in rr], float)
        out[f"{key}_mean"] = float(v.mean()) if len(rr) else None
        out[f"{key}_sd"] = float(v.std(ddof=1)) if len(rr) > 1 else None
    out["mean_step"] = _mean([r["step"] for r in rr])
    return out


def cover_time_row(cell, steps):
    """Fig. 5.12 point: ``steps`` = coverage steps of the trials (None = not covered)."""
    cov = [x for x in steps if x is not None]
    return dict(
        cell, trials=len(steps), covered=len(cov), mean=_mean(cov), median=float(np.median(cov)) if cov else None
    )
