"""World hypotheses (thesis Ch.5 §2, §4): partial embedded graphs with dangling edges, and their expansion.

A :class:`Model` is one node of the exploration tree: a partial rotation
system whose vertices are the distinct places the hypothesis says the robot
has visited, each with its sensed degree, its edge slots in the robot's
cyclic order (slot 0 = the edge by which the vertex was first entered; for
the start vertex the robot's initial reference), and each slot either joined
to a slot of another vertex (a traversed edge) or *dangling* (an edge the
hypothesis says is still unexplored).  ``cur`` is the dart by which the robot
entered its current vertex.  Dart arrays as in :mod:`.world`: slot ``i`` of
vertex ``v`` is dart ``off[v] + i``; ``alpha[d]`` the opposite dart or -1.

Expansion of a model by one move (action ``r``, sensed degree ``d``), the
leaving dart being ``out = slot cur + r`` of the current vertex:

* ``out`` already joined: the model predicts the next vertex; it survives iff
  that vertex has degree ``d`` (a single child: *follow*);
* ``out`` dangling: one child per consistent correspondence -- the robot is at
  a **new** vertex of degree ``d`` entered by its slot 0 (the OLD-LOOKS-NEW
  case when wrong), or it **matches** a previously seen vertex ``u`` of degree
  ``d`` entered by one of ``u``'s dangling slots ``j`` (every ``j``: each is a
  different embedding).  Worlds are simple graphs, so ``u`` may be neither the
  current vertex nor one of its neighbours already.

Every model of the tree contains exactly the walked edges, so it reproduces
the trace (:func:`replays`), and different models are different
correspondences (no duplicates arise; see the tests).  Ranking (§4, Occam's
razor): fewest vertices, then fewest dangling edges (:func:`model_key`).
"""

from __future__ import annotations

__all__ = [
    "Model",
    "initial_model",
    "expand",
    "candidates",
    "leaving_dart",
    "match_targets",
    "materialize",
    "replays",
    "model_key",
    "build_model",
    "FOLLOW",
    "NEW",
    "MATCH",
]

FOLLOW, NEW, MATCH = -1, 0, 1


class Model:
    """Partial embedded graph + robot position (see module docstring).

    ``owner``, ``off``, ``deg``, ``vtime`` and ``bydeg`` are shared between a
    model and its copies and replaced (never mutated) when a vertex is added;
    ``alpha`` is copied on branching.  ``vtime[u]`` = trace time at which ``u``
    was created; ``bydeg[d]`` = the vertices of degree ``d`` (tuple, in order).
    """

    __slots__ = ("alpha", "owner", "off", "deg", "vtime", "cur", "nd", "bydeg")

    def __init__(self, alpha, owner, off, deg, vtime, cur, nd, bydeg=None):
        self.alpha, self.owner, self.off, self.deg, self.vtime, self.cur, self.nd = (
            alpha,
            owner,
            off,
            deg,
            vtime,
            cur,
            nd,
        )
        if bydeg is None:
            bydeg = {}
            for u, du in enumerate(deg):
                bydeg[du] = bydeg.get(du, ()) + (u,)
        self.bydeg = bydeg

    @property
    def nv(self) -> int:
        return len(self.off)

    @property
    def n_dangling(self) -> int:
        return self.nd

    @property
    def n_edges(self) -> int:
        """Joined (traversed) edges."""
        return (len(self.alpha) - self.nd) // 2

    @property
    def closed(self) -> bool:
        return self.nd == 0

    @property
    def key(self) -> tuple[int, int]:
        return (len(self.off), self.nd)

    def copy(self) -> Model:
        return Model(self.alpha[:], self.owner, self.off, self.deg, self.vtime, self.cur, self.nd, self.bydeg)

    def rotation(self) -> list[list[int | None]]:
        """Per vertex, the neighbour in each slot (None = dangling), slot 0 first."""
        out = []
        for v in range(len(self.off)):
            o = self.off[v]
            out.append([None if self.alpha[o + i] < 0 else self.owner[self.alpha[o + i]] for i in range(self.deg[v])])
        return out

    def edges(self) -> list[tuple[int, int, int, int]]:
        """Joined edges as (u, slot of u, w, slot of w) with dart(u) < dart(w)."""
        out = []
        for d, e in enumerate(self.alpha):
            if e > d:
                u, w = self.owner[d], self.owner[e]
                out.append((u, d - self.off[u], w, e - self.off[w]))
        return out

    def current(self) -> tuple[int, int]:
        v = self.owner[self.cur]
        return v, self.cur - self.off[v]

    def __repr__(self):
        return f"Model(vertices={self.nv}, edges={self.n_edges}, dangling={self.nd})"


def model_key(m: Model) -> tuple[int, int]:
    """Simplicity ranking of §4: (number of vertices, number of dangling edges); smaller is better."""
    return (len(m.off), m.nd)


def initial_model(d0: int) -> Model:
    """The root of the exploration tree: one vertex of degree ``d0``, robot at its slot 0."""
    if not isinstance(d0, int) or d0 < 1:
        raise ValueError(f"initial degree must be a positive integer, got {d0!r}")
    return Model([-1] * d0, [0] * d0, [0], [d0], [0], 0, d0, {d0: (0,)})


def leaving_dart(m: Model, cur: int, r: int) -> int:
    """The dart by which action ``r`` leaves the vertex entered by dart ``cur`` (``r`` slots after ``cur``).

    ``search`` inlines this in its per-model loop."""
    o = m.off[m.owner[cur]]
    return o + (cur - o + r) % m.deg[m.owner[cur]]


def candidates(m: Model, r: int, d: int):
    """Consistent children of ``m`` for action ``r`` and sensed degree ``d``, not yet built.

    Returns a list of ``(nv, nd, kind, out, target)``: the child's key, its kind
    (FOLLOW, MATCH or NEW), the leaving dart and the dart entered (MATCH/FOLLOW;
    -1 for NEW).  Order: follow; else matches by vertex then slot, then new.
    """
    out = leaving_dart(m, m.cur, r)
    e = m.alpha[out]
    nv = len(m.off)
    v = m.owner[out]
    if e >= 0:
        return [(nv, m.nd, FOLLOW, out, e)] if m.deg[m.owner[e]] == d else []
    nd2 = m.nd - 2
    res = [(nv, nd2, MATCH, out, x) for x in match_targets(m, v, d)]
    res.append((nv + 1, m.nd + d - 2, NEW, out, -1))
    return res


def match_targets(m: Model, v: int, d: int) -> list:
    """Darts by which a move from vertex ``v`` may enter an old vertex of degree ``d``: the dangling slots of
    every vertex of that degree that is neither ``v`` nor already a neighbour of ``v`` (simple graphs)."""
    same = m.bydeg.get(d)
    if not same:
        return []
    owner, off, alpha = m.owner, m.off, m.alpha
    o = off[v]
    nbrs = {owner[alpha[o + i]] for i in range(m.deg[v]) if alpha[o + i] >= 0}
    nbrs.add(v)
    return [off[u] + j for u in same if u not in nbrs for j in range(d) if alpha[off[u] + j] < 0]


def materialize(m: Model, kind: int, out: int, target: int, d: int, t: int, inplace: bool) -> Model:
    """Build the child of ``m`` described by a candidate (``inplace`` reuses ``m``'s storage)."""
    c = (
        m
        if inplace
        else (m.copy() if kind != NEW else Model(m.alpha, m.owner, m.off, m.deg, m.vtime, m.cur, m.nd, m.bydeg))
    )
    if kind == FOLLOW:
        c.cur = target
    elif kind == MATCH:
        c.alpha[out] = target
        c.alpha[target] = out
        c.cur = target
        c.nd -= 2
    else:
        nv = len(c.off)
        base = len(c.alpha)
        if inplace:
            c.alpha.extend([-1] * d)
        else:  # c still shares m.alpha: build a new list
            c.alpha = c.alpha + [-1] * d
        c.owner = c.owner + [nv] * d
        c.off = c.off + [base]
        c.deg = c.deg + [d]
        c.vtime = c.vtime + [t]
        bd = dict(c.bydeg)
        bd[d] = bd.get(d, ()) + (nv,)
        c.bydeg = bd
        c.alpha[out] = base
        c.alpha[base] = out
        c.cur = base
        c.nd += d - 2
    return c


def expand(m: Model, r: int, d: int, t: int = 0) -> list[Model]:
    """Every consistent child of ``m`` (reference implementation; ``m`` is left unchanged)."""
    return [materialize(m, kind, out, target, d, t, inplace=False) for (_, _, kind, out, target) in candidates(m, r, d)]


def replays(m: Model, degrees, actions) -> bool:
    """Whether the model reproduces the trace: from its start dart, every action leads along a joined
    edge to a vertex of the sensed degree, ending at the model's current dart."""
    if len(degrees) != len(actions) + 1:
        raise ValueError("degrees must have one more entry than actions")
    if m.deg[0] != degrees[0]:
        return False
    cur = 0
    for r, d in zip(actions, degrees[1:]):
        e = m.alpha[leaving_dart(m, cur, r)]
        if e < 0 or m.deg[m.owner[e]] != d:
            return False
        cur = e
    return cur == m.cur


def build_model(degrees, actions, decisions) -> Model:
    """The model of one correspondence, built move by move from its decisions.

    ``decisions[t]`` is ('follow',), ('new',) or ('match', dart) as returned by
    ``Exploration.true_decisions()`` (so ``build_model(*ex.trace, ex.true_decisions())``
    is the true model).  Raises ValueError if a decision is inconsistent with the trace.
    """
    if len(decisions) != len(actions):
        raise ValueError("decisions must have one entry per move")
    m = initial_model(degrees[0])
    for t, (r, d, dec) in enumerate(zip(actions, degrees[1:], decisions), start=1):
        cs = candidates(m, r, d)
        pick = None
        for c in cs:
            kind = c[2]
            if (
                (dec[0] == "follow" and kind == FOLLOW)
                or (dec[0] == "new" and kind == NEW)
                or (dec[0] == "match" and kind == MATCH and c[4] == dec[1])
            ):
                pick = c
                break
        if pick is None:
            raise ValueError(f"decision {dec!r} at move {t} is not consistent with the trace")
        m = materialize(m, pick[2], pick[3], pick[4], d, t, inplace=False)
    return m
