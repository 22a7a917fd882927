"""Search through the exploration tree (thesis Ch.5 §4).

* :func:`beam_search` -- the heuristic weighted search: after every move,
  expand every kept model, rank the consistent children by simplicity
  (fewest vertices, then fewest dangling edges) and keep the ``N`` best.
  Ties keep generation order (children of better-ranked parents first; per
  parent: matches by vertex and slot, then the new vertex).
* :func:`dst_search` -- the baseline of Dudek et al.: keep every consistent
  child except those with more vertices than ``T = gamma * s + C`` (Eq. 5.1),
  ``s`` = vertices of the smallest incomplete (not closed) model.  Memory is
  unbounded; ``max_models`` aborts a run that outgrows it.
* :func:`unbounded_search` -- the full exploration tree (``max_models`` cap;
  ``stop_at`` ends the run at the first level with at least that many models,
  as in Table 5.2).
* :func:`doubling_search` -- the off-line variant of Table 5.3: re-run the
  beam search on the same trace with N = 1, 2, 4, ... until solved or N
  exceeds ``n_max``.

All take the trace as ``degrees`` (T + 1 sensed degrees) and ``actions`` (T
moves).  ``truth`` (``Exploration.true_decisions()``) is optional and used only
for diagnostics: whether and at which rank the model of the true
correspondence is still kept after every move.  It never influences which
models are kept.

Implementation: a follow step (the leaving edge is already in the model)
updates the model in place; children of a branching step are first
enumerated as ``(key, parent, choice)`` tuples, ranked and cut, and only the
survivors are built (the last survivor of a parent reuses the parent's
storage).  The per-move cost is O(models x vertices) on branching moves and
O(models) otherwise.
"""

from __future__ import annotations

import heapq
import time
from dataclasses import dataclass, field
from operator import itemgetter

from tqdm import tqdm

from .hypotheses import MATCH, NEW, initial_model, match_targets, materialize

__all__ = ["METHODS", "SearchResult", "beam_search", "dst_search", "unbounded_search", "doubling_search", "run_search"]

_key = itemgetter(0, 1)


@dataclass
class SearchResult:
    """Outcome of one search over one trace.

    ``models``: kept at the end, ranked.  ``max_models``: memory usage, the most
    models kept at any level.  ``n_models[t]``: models kept after move ``t``.
    ``n_candidates``: consistent children generated in all (work).
    ``died_step``: move at which every model became inconsistent (beam too
    narrow), ``aborted_step``: move at which ``max_models`` was exceeded,
    ``stopped_step``: move at which ``stop_at`` was reached.  With ``truth``:
    ``true_lost_step`` (move at which the true model was dropped, None = kept)
    and ``true_rank[t]`` (its competition rank after move ``t``: 1 + number of
    kept models strictly simpler; None once lost).
    """

    method: str
    params: dict
    models: list
    max_models: int
    n_models: list
    n_candidates: int
    n_steps: int
    runtime_s: float
    died_step: int | None = None
    aborted_step: int | None = None
    stopped_step: int | None = None
    true_lost_step: int | None = None
    true_rank: list | None = None
    true_index: int | None = None
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """The search ran to the end of the trace with at least one model."""
        return self.died_step is None and self.aborted_step is None


def _check_trace(degrees, actions):
    if len(degrees) != len(actions) + 1:
        raise ValueError(f"trace: degrees must have one more entry than actions, got {len(degrees)} and {len(actions)}")
    for t, d in enumerate(degrees):
        if not isinstance(d, int) or d < 1:
            raise ValueError(f"trace: degrees[{t}] must be a positive integer, got {d!r}")


def _face_darts(alpha, owner, off, deg, d0):
    """Darts (corners) of the face of the partial map through dart ``d0``; a dangling dart is a pendant stub."""
    out = set()
    d = d0
    while d not in out:
        out.add(d)
        e = alpha[d]
        if e < 0:
            e = d
        u = owner[e]
        o = off[u]
        d = o + (e - o + 1) % deg[u]
    return out


def _children(models, r, d, ti, tdec, planar):
    """Every model's consistent children for the move out of its current vertex's port ``r`` into a vertex of
    degree ``d``: (candidates, whether any is lazy (a new edge: a match or a new vertex, built only if
    selected), the true model's child or None).  A candidate is (n_vertices, n_free_darts, model) for a
    known edge (the model moved on in place) or (n_vertices, n_free_darts, parent index, kind, dart, target)
    for a new one; ``ti``/``tdec``: the true model's index and decision (None without truth)."""
    cands = []
    app = cands.append
    lazy = False
    tc = None
    for pi, m in enumerate(models):
        cur = m.cur
        owner = m.owner
        off = m.off
        deg = m.deg
        alpha = m.alpha
        v = owner[cur]
        o = off[v]
        D = deg[v]
        out = o + (cur - o + r) % D
        e = alpha[out]
        if e >= 0:
            if deg[owner[e]] == d:
                m.cur = e
                item = (len(off), m.nd, m)
                app(item)
                if pi == ti:
                    tc = item
            continue
        lazy = True
        nv = len(off)
        nd2 = m.nd - 2
        is_true = pi == ti
        same = m.bydeg.get(d)
        if not same:
            pass
        elif planar:
            # joining two stubs keeps the map planar iff they lie on the same face
            targets = match_targets(m, v, d)
            face = _face_darts(alpha, owner, off, deg, out) if targets else ()
            for x in targets:
                if x in face:
                    item = (nv, nd2, pi, MATCH, out, x)
                    app(item)
                    if is_true and tdec[0] == "match" and tdec[1] == x:
                        tc = item
        else:  # match_targets, inlined: the hot path
            nbrs = {owner[alpha[o + i]] for i in range(D) if alpha[o + i] >= 0}
            nbrs.add(v)
            for u in same:
                if u not in nbrs:
                    ou = off[u]
                    for j in range(d):
                        if alpha[ou + j] < 0:
                            item = (nv, nd2, pi, MATCH, out, ou + j)
                            app(item)
                            if is_true and tdec[0] == "match" and tdec[1] == ou + j:
                                tc = item
        item = (nv + 1, m.nd + d - 2, pi, NEW, out, -1)
        app(item)
        if is_true and tdec[0] == "new":
            tc = item
    return cands, lazy, tc


def _materialize_all(models, sel, d, t):
    """The selected candidates as models: known-edge ones as they are, the lazy ones built (a parent's last
    selected child reuses the parent in place)."""
    last = {}
    for k, c in enumerate(sel):
        if len(c) == 6:
            last[c[2]] = k
    new = []
    for k, c in enumerate(sel):
        if len(c) == 3:
            new.append(c[2])
        else:
            new.append(materialize(models[c[2]], c[3], c[4], c[5], d, t, inplace=last[c[2]] == k))
    return new


def _rank(models, ti) -> int:
    """The true model's rank: 1 + the number of models before it with a different key (ties share a rank)."""
    k = ti
    kt = models[ti].key
    while k > 0 and models[k - 1].key == kt:
        k -= 1
    return k + 1


def _run(
    degrees, actions, method, select, params, truth=None, max_models=None, stop_at=None, progress=False, planar=False
):
    _check_trace(degrees, actions)
    if truth is not None and len(truth) != len(actions):
        raise ValueError("truth must have one decision per move")
    t0 = time.perf_counter()
    models = [initial_model(degrees[0])]
    ti = 0 if truth is not None else None
    n_models = [1]
    ranks = [1] if truth is not None else None
    lost = None
    n_cand = 0
    maxm = 1
    died = aborted = stopped = None
    T = len(actions)
    it = range(1, T + 1)
    if progress:
        it = tqdm(it, desc=f"{method} search", leave=False, mininterval=0.5)
    for t in it:
        r = actions[t - 1]
        d = degrees[t]
        tdec = truth[t - 1] if ti is not None else None
        cands, lazy, tc = _children(models, r, d, ti, tdec, planar)
        n_cand += len(cands)
        if ti is not None and tc is None:
            raise AssertionError(f"internal error: the true model has no consistent child at move {t}")
        if not cands:
            died = t
            models = []
            n_models.append(0)
            if ranks is not None:
                ranks.append(None)
                lost = lost or t
                ti = None
            break
        if lazy:
            sel = select(cands)
            if max_models is not None and len(sel) > max_models:
                aborted = t
                models = []
                n_models.append(len(sel))
                maxm = max(maxm, len(sel))
                if ranks is not None and ti is not None:
                    ranks.append(None)
                    lost = lost or t
                    ti = None
                break
            new = _materialize_all(models, sel, d, t)
            if ti is not None:
                ti = next((k for k, c in enumerate(sel) if c is tc), None)
                if ti is None:
                    lost = t
            models = new
        else:
            # no branching: keys unchanged, order kept, nothing to prune (the DST threshold can only grow)
            if ti is not None:
                ti = next(k for k, c in enumerate(cands) if c is tc)
            models = [c[2] for c in cands]
        if ranks is not None:
            ranks.append(None if ti is None else _rank(models, ti))
        n_models.append(len(models))
        if len(models) > maxm:
            maxm = len(models)
        if stop_at is not None and len(models) >= stop_at:
            stopped = t
            break
    return SearchResult(
        method=method,
        params=params,
        models=models,
        max_models=maxm,
        n_models=n_models,
        n_candidates=n_cand,
        n_steps=T,
        runtime_s=time.perf_counter() - t0,
        died_step=died,
        aborted_step=aborted,
        stopped_step=stopped,
        true_lost_step=lost,
        true_rank=ranks,
        true_index=ti,
    )


def _check_int(name, v, lo=1):
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")


def beam_search(degrees, actions, n: int, *, planar: bool = False, truth=None, progress=False) -> SearchResult:
    """Heuristic weighted search keeping the ``n`` simplest models after every move.

    ``planar=True`` (not in the thesis) also drops every model whose partial
    rotation system is not planar: a match is only generated when the two
    dangling slots it joins lie on the same face of the model.
    """
    _check_int("search.n", n)

    def select(cands):
        if len(cands) > n:
            return heapq.nsmallest(n, cands, key=_key)
        return sorted(cands, key=_key)

    return _run(
        degrees, actions, "beam", select, {"n": n, "planar": planar}, truth=truth, progress=progress, planar=planar
    )


def dst_search(
    degrees,
    actions,
    gamma: float = 1.05,
    c: float = 2.0,
    *,
    max_models: int | None = 200_000,
    planar: bool = False,
    truth=None,
    progress=False,
) -> SearchResult:
    """Dudek size threshold pruning (Eq. 5.1): drop children with more than gamma * s + C vertices."""
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not gamma >= 1.0:
        raise ValueError(f"search.gamma must be a number >= 1, got {gamma!r}")
    if isinstance(c, bool) or not isinstance(c, (int, float)) or not c >= 0:
        raise ValueError(f"search.c must be a number >= 0, got {c!r}")
    if max_models is not None:
        _check_int("search.max_models", max_models)
    g, cc = float(gamma), float(c)

    def select(cands):
        sel = sorted(cands, key=_key)
        inc = [x[0] for x in sel if x[1] > 0]
        s = inc[0] if inc else sel[0][0]
        thr = g * s + cc + 1e-9
        if sel[-1][0] <= thr:
            return sel
        return [x for x in sel if x[0] <= thr]

    return _run(
        degrees,
        actions,
        "dst",
        select,
        {"gamma": g, "c": cc, "max_models": max_models, "planar": planar},
        truth=truth,
        max_models=max_models,
        progress=progress,
        planar=planar,
    )


def unbounded_search(
    degrees,
    actions,
    *,
    max_models: int | None = 200_000,
    stop_at: int | None = None,
    planar: bool = False,
    ranked: bool = True,
    truth=None,
    progress=False,
) -> SearchResult:
    """The full exploration tree: every consistent model (``max_models`` aborts, ``stop_at`` stops).

    ``ranked=False`` keeps each level in generation order (the tree's left-to-right order:
    children of earlier models first; per model, matches by vertex and slot, then new),
    e.g. to take "the first k hypotheses generated" (Table 5.2).
    """
    if max_models is not None:
        _check_int("search.max_models", max_models)
    if stop_at is not None:
        _check_int("stop_at", stop_at)
    select = (lambda cands: sorted(cands, key=_key)) if ranked else (lambda cands: cands)
    return _run(
        degrees,
        actions,
        "unbounded",
        select,
        {"max_models": max_models, "stop_at": stop_at, "planar": planar},
        truth=truth,
        max_models=max_models,
        stop_at=stop_at,
        progress=progress,
        planar=planar,
    )


def doubling_search(
    degrees,
    actions,
    solved,
    *,
    n_start: int = 1,
    n_max: int = 10_000,
    factor: int = 2,
    planar: bool = False,
    truth=None,
    progress=False,
):
    """Off-line doubling of N (Table 5.3): beam search with N = n_start, n_start * factor, ... <= n_max.

    ``solved(result) -> bool`` decides success (e.g. a model isomorphic to the
    world is kept).  Returns ``(result of the last attempt, attempts)`` where
    attempts is a list of ``{"n", "solved", "runtime_s", "max_models"}``.
    """
    _check_int("search.n_start", n_start)
    _check_int("search.n_max", n_max)
    _check_int("search.factor", factor, lo=2)
    attempts = []
    n = n_start
    res = None
    while n <= n_max:
        res = beam_search(degrees, actions, n, planar=planar, truth=truth, progress=progress)
        ok = bool(solved(res))
        attempts.append({"n": n, "solved": ok, "runtime_s": res.runtime_s, "max_models": res.max_models})
        if ok:
            break
        n *= factor
    return res, attempts


METHODS = ("beam", "dst", "unbounded", "doubling")


def run_search(
    degrees,
    actions,
    method: str = "beam",
    *,
    n: int = 100,
    gamma: float = 1.05,
    c: float = 2.0,
    max_models: int | None = 200_000,
    planar: bool = False,
    solved=None,
    n_start: int = 1,
    n_max: int = 10_000,
    truth=None,
    progress=False,
) -> SearchResult:
    """One search of the trace by ``method``: 'beam' (``n``), 'dst' (``gamma``, ``c``, ``max_models``),
    'unbounded' (``max_models``) or 'doubling' (beam with N = ``n_start``, 2 ``n_start``, ... <= ``n_max``
    until ``solved(result)``).

    For 'doubling' the result is the last attempt's, with ``runtime_s`` the sum over the attempts and
    ``extra`` = ``{"doubling_attempts": [...], "n_used": N or None}``.
    """
    if method == "beam":
        return beam_search(degrees, actions, n, planar=planar, truth=truth, progress=progress)
    if method == "dst":
        return dst_search(
            degrees, actions, gamma, c, max_models=max_models, planar=planar, truth=truth, progress=progress
        )
    if method == "unbounded":
        return unbounded_search(degrees, actions, max_models=max_models, planar=planar, truth=truth, progress=progress)
    if method == "doubling":
        if not callable(solved):
            raise ValueError("search.method 'doubling' needs solved(result) -> bool")
        res, att = doubling_search(
            degrees, actions, solved, n_start=n_start, n_max=n_max, planar=planar, truth=truth, progress=progress
        )
        if res is None:
            raise ValueError(f"search.n_start must be <= search.n_max, got {n_start} and {n_max}")
        res.runtime_s = sum(a["runtime_s"] for a in att)
        res.extra = {"doubling_attempts": att, "n_used": att[-1]["n"] if att[-1]["solved"] else None}
        return res
    raise ValueError(f"search.method must be one of {', '.join(METHODS)}; got {method!r}")
