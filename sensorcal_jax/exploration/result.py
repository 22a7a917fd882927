"""Result of one mapping run: ranked hypotheses, the success test, summaries, JSON and plots.

    from sensorcal_jax.exploration import infer_map, random_world
    res = infer_map(random_world(10, 1.4, seed=0), strategy="lbe", n=100, seed=0)
    res.summary()["solved"], res.true_rank; res.plot("top.png"); res.to_json("hypotheses.json")

Success test (thesis §5): after the trace, is one of the kept models
isomorphic to the world as an embedded graph (rotation system respected,
orientation preserved), and at which rank?  Ranks are competition ranks by
the §4 key (1 + number of kept models strictly simpler), so tied models share
a rank; ``true_position`` is the 0-based place in the kept list (ties in
generation order).  Diagnostics that use the truth (which model is the true
correspondence, which edges are wrong) map each model vertex to the world
vertex the robot was at when the model created it.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..figstyle import legend_below
from .figures import _save, plot_cover_time, plot_doubling, plot_dst_vs_beam, plot_model_sizes, plot_sweep
from .hypotheses import Model
from .isomorphism import WorldMatcher
from .search import SearchResult, run_search
from .strategies import Exploration, explore, make_strategy, strategy_label

__all__ = [
    "MappingResult",
    "evaluate",
    "infer_map",
    "model_world_map",
    "wrong_edges",
    "wilson_interval",
    "mcnemar_worse_p",
    "plot_sweep",
    "plot_dst_vs_beam",
    "plot_doubling",
    "plot_model_sizes",
    "plot_cover_time",
]


def model_world_map(model: Model, ex: Exploration):
    """For each model vertex: (world vertex, slot offset) where the robot was when the vertex was created."""
    return [(ex.vertices[t], ex.arrivals[t]) for t in model.vtime]


def wrong_edges(model: Model, ex: Exploration):
    """Flags, one per ``model.edges()`` entry: True when the edge joins darts that are not joined in the world."""
    w = ex.world
    mp = model_world_map(model, ex)
    out = []
    for u, su, x, sx in model.edges():
        U, au = mp[u]
        X, ax = mp[x]
        du = w.off[U] + (au + su) % w.deg[U]
        dx = w.off[X] + (ax + sx) % w.deg[X]
        out.append(w.alpha[du] != dx)
    return out


def evaluate(models, matcher: WorldMatcher):
    """Per kept model: isomorphic to the world?  Returns (flags, true_rank or None, true_position or None)."""
    flags = [matcher.matches(m) for m in models]
    pos = next((i for i, f in enumerate(flags) if f), None)
    if pos is None:
        return flags, None, None
    k = models[pos].key
    rank = 1 + sum(1 for m in models[:pos] if m.key < k)
    return flags, rank, pos


@dataclass
class MappingResult:
    """One exploration + search, evaluated against the world (see module docstring)."""

    exploration: Exploration
    search: SearchResult
    iso: list
    true_rank: int | None
    true_position: int | None
    setup_s: float = 0.0
    search_s: float = 0.0
    extra: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        state = f"true model ranked {self.true_rank}" if self.solved else "true model not among the kept"
        return f"MappingResult({len(self.search.models)} models kept, {state}, {self.setup_s + self.search_s:.2f} s)"

    @property
    def solved(self) -> bool:
        return self.true_rank is not None

    @property
    def models(self):
        return self.search.models

    def rank_one_from(self):
        """First move from which the true correspondence was ranked first at every later move (None if never)."""
        rk = self.search.true_rank
        if rk is None or rk[-1] != 1:
            return None
        t = len(rk) - 1
        while t > 0 and rk[t - 1] == 1:
            t -= 1
        return t

    def summary(self) -> dict:
        ex, s = self.exploration, self.search
        w = ex.world
        out = {
            "solved": self.solved,
            "true_rank": self.true_rank,
            "true_position": self.true_position,
            "n_tied_with_true": (
                None
                if self.true_position is None
                else sum(1 for m in s.models if m.key == s.models[self.true_position].key) - 1
            ),
            "coverage_step": ex.coverage_step,
            "node_coverage_step": ex.node_coverage_step,
            "n_steps": ex.n_steps,
            "max_models": s.max_models,
            "n_models_final": len(s.models),
            "n_candidates": s.n_candidates,
            "runtime_s": s.runtime_s,
            "strategy": strategy_label(ex.strategy),
            "search": {"method": s.method, **s.params},
            "world": {"n_nodes": w.n, "n_edges": w.m, "edge_ratio": w.edge_ratio, "genus": w.genus()},
            "start": {"vertex": str(w.labels[ex.vertices[0]]), "slot": ex.arrivals[0]},
            "died_step": s.died_step,
            "aborted_step": s.aborted_step,
            "true_model_lost_step": s.true_lost_step,
            "true_model_rank_one_from": self.rank_one_from(),
        }
        out.update(self.search.extra)
        out.update(self.extra)
        return out

    def hypotheses(self, limit: int | None = None) -> list[dict]:
        """The kept models, best first, as plain dicts (rotation: per vertex the neighbour in each slot)."""
        ex = self.exploration
        w = ex.world
        out = []
        models = self.search.models if limit is None else self.search.models[:limit]
        for i, m in enumerate(models):
            k = m.key
            rank = 1 + sum(1 for x in self.search.models[:i] if x.key < k)
            wrong = wrong_edges(m, ex)
            mp = model_world_map(m, ex)
            out.append(
                {
                    "rank": rank,
                    "position": i,
                    "n_vertices": m.nv,
                    "n_edges": m.n_edges,
                    "n_dangling": m.nd,
                    "closed": m.closed,
                    "isomorphic_to_world": bool(self.iso[i]),
                    "n_wrong_edges": int(sum(wrong)),
                    "degrees": list(m.deg),
                    "rotation": m.rotation(),
                    "created_at_step": list(m.vtime),
                    "world_vertex_at_creation": [str(w.labels[v]) for v, _ in mp],
                    "robot_at": list(m.current()),
                }
            )
        return out

    def to_json(self, path, limit: int | None = None):
        with open(path, "w") as f:
            json.dump({"summary": self.summary(), "hypotheses": self.hypotheses(limit)}, f, indent=1)

    def plot(self, path=None, top: int = 3, axes=None):
        """Fig. 5.6 style: the ``top`` simplest kept models drawn on the world's layout (grey, the truth); model
        edges black, red dotted where the world has no such edge, dangling edges as short orange stubs along
        the world edge they stand for; one legend below naming every mark drawn."""
        import matplotlib.pyplot as plt  # deferred: pyplot is slow and picks a backend; only plots need it

        w = self.exploration.world
        if w.positions is None:
            raise ValueError("the world has no positions to draw on")
        models = self.search.models[:top]
        k = max(1, len(models))
        if axes is None:
            fig, axes = plt.subplots(1, k, figsize=(max(4.2 * k, 9.0), 4.4), squeeze=False)
            axes = axes[0]
        else:
            fig = axes[0].figure
        for i, ax in enumerate(axes):
            _draw_world(ax, w)
            if i >= len(models):
                ax.set_title("(no model kept)")
                continue
            m = models[i]
            _draw_model(ax, m, self.exploration)
            flag = ", the same as the world" if self.iso[i] else ""
            ax.set_title(
                f"{chr(ord('a') + i)}) rank {1 + sum(1 for x in models[:i] if x.key < m.key)}: "
                f"{m.nv} vertices, {m.nd} dangling edges{flag}",
                fontsize=9,
            )
        s = self.summary()
        ex = self.exploration
        fig.suptitle(
            f"the {len(models)} simplest maps kept by {s['strategy']} (N = {self.search.params.get('n', '-')} "
            f"hypotheses, {ex.n_steps} steps; every edge seen by step {ex.coverage_step})",
            fontsize=10,
        )
        fig.tight_layout()
        legend_below(fig, axes, ncol=3)
        if path is not None:
            _save(fig, path)
        return axes


def _draw_world(ax, w):
    """The world's edges and vertices, thick and light grey, on its layout (no unit)."""
    P = w.positions
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_xlabel("x (world layout, no unit)")
    ax.set_ylabel("y (world layout, no unit)")
    for a, b in w.edges():
        ax.plot(*P[[a, b]].T, color="0.88", lw=5, zorder=0, solid_capstyle="round", label="truth: world edge")
    ax.scatter(P[:, 0], P[:, 1], s=70, c="0.85", zorder=0, label="truth: world vertex")


def _draw_model(ax, m, ex):
    """One model on the world's layout: each model vertex at the world vertex the robot was at when it was made
    (several on one world vertex fanned out, red), edges black or red dotted (not in the world), dangling
    edges as orange stubs."""
    w = ex.world
    P = w.positions
    span = float(np.ptp(P, axis=0).max()) or 1.0
    mp = model_world_map(m, ex)
    count = {}
    xy = []
    for v, _ in mp:
        c = count.get(v, 0)
        count[v] = c + 1
        ang = 2.4 * c
        xy.append(P[v] + (0.0 if c == 0 else 0.06 * span) * np.array([np.cos(ang), np.sin(ang)]))
    xy = np.array(xy)
    for (u, _su, x, _sx), bad in zip(m.edges(), wrong_edges(m, ex)):
        ax.plot(
            *xy[[u, x]].T,
            color="tab:red" if bad else "k",
            ls=":" if bad else "-",
            lw=1.6 if bad else 1.3,
            zorder=1,
            label="model edge the world does not have" if bad else "model edge",
        )
    for u in range(m.nv):
        U, au = mp[u]
        for s in range(m.deg[u]):
            if m.alpha[m.off[u] + s] < 0:
                tgt = w.rotation[U][(au + s) % w.deg[U]]
                vec = P[tgt] - P[U]
                vec = vec / (np.linalg.norm(vec) or 1.0) * 0.12 * span
                ax.plot(
                    [xy[u, 0], xy[u, 0] + vec[0]],
                    [xy[u, 1], xy[u, 1] + vec[1]],
                    color="tab:orange",
                    lw=1.3,
                    zorder=1,
                    label="dangling model edge (not yet joined)",
                )
    dup = np.array([count[v] > 1 for v, _ in mp])
    if not dup.all():
        ax.scatter(xy[~dup, 0], xy[~dup, 1], s=36, c="k", zorder=2, label="model vertex")
    if dup.any():
        ax.scatter(xy[dup, 0], xy[dup, 1], s=36, c="tab:red", zorder=2, label="model vertex, several on one place")


def infer_map(
    world,
    strategy="lbe",
    *,
    p: float | None = None,
    method: str = "beam",
    n: int = 100,
    planar: bool = False,
    gamma: float = 1.05,
    c: float = 2.0,
    max_models: int | None = 200_000,
    n_start: int = 1,
    n_max: int = 10_000,
    until: str = "coverage",
    steps: int | None = None,
    max_steps: int = 100_000,
    seed: int | None = None,
    rng: np.random.Generator | None = None,
    start=None,
    track_truth: bool = True,
    progress: bool = False,
) -> MappingResult:
    """Explore ``world`` with ``strategy`` and search the exploration tree; evaluate against the world.

    ``method`` (see :func:`run_search`): 'beam' (keep ``n``), 'dst' (Eq. 5.1
    with ``gamma``, ``c``), 'unbounded', or 'doubling' (N = ``n_start``,
    2 ``n_start``, ... <= ``n_max`` until the world is among the kept models);
    ``planar`` keeps only planar models (an extension, not in the thesis).
    Seeded by ``seed`` or a numpy Generator ``rng`` (start vertex, start
    reference and LBE's choices).
    """
    if rng is None:
        if seed is None:
            raise ValueError("infer_map needs an explicit seed or rng")
        rng = np.random.default_rng(seed)
    strat = make_strategy(strategy, p) if not hasattr(strategy, "start") else strategy
    t0 = time.perf_counter()
    ex = explore(world, strat, rng=rng, until=until, steps=steps, max_steps=max_steps, start=start)
    truth = ex.true_decisions() if track_truth else None
    matcher = WorldMatcher(world)
    t1 = time.perf_counter()
    s = run_search(
        *ex.trace,
        method,
        n=n,
        gamma=gamma,
        c=c,
        max_models=max_models,
        planar=planar,
        solved=lambda r: evaluate(r.models, matcher)[1] is not None,
        n_start=n_start,
        n_max=n_max,
        truth=truth,
        progress=progress,
    )
    t2 = time.perf_counter()
    flags, rank, pos = evaluate(s.models, matcher)
    return MappingResult(ex, s, flags, rank, pos, setup_s=t1 - t0, search_s=t2 - t1)


def wilson_interval(k: int, n: int, z: float = 1.96):
    """Wilson interval of a binomial fraction ``k / n`` (95% for ``z = 1.96``); (None, None) when ``n = 0``."""
    if n == 0:
        return (None, None)
    ph = k / n
    den = 1 + z * z / n
    c = (ph + z * z / (2 * n)) / den
    h = z * math.sqrt(ph * (1 - ph) / n + z * z / (4 * n * n)) / den
    return (max(0.0, c - h), min(1.0, c + h))


def mcnemar_worse_p(b: int, c: int) -> float:
    """Exact one-sided McNemar p-value that the second method is worse than the first: ``b`` pairs solved by
    the first only, ``c`` by the second only; P(X >= b) for X ~ Binomial(b + c, 1/2) (1.0 when b + c = 0)."""
    for name, v in (("b", b), ("c", c)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"{name} must be a non-negative integer count, got {v!r}")
    if b + c == 0:
        return 1.0
    from scipy.stats import binomtest  # deferred: scipy.stats takes ~1 s to import; only dst_vs_beam's test

    return float(binomtest(int(b), int(b + c), 0.5, alternative="greater").pvalue)
