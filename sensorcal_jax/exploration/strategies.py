"""Exploration strategies of thesis Ch.5 §3 and the robot's walk through a world.

A strategy sees only what the robot senses: the degree of each vertex it
reaches.  It answers with the next action ``r`` of the transition function
(leave by the edge ``r`` slots counter-clockwise after the edge it arrived by;
``r = 0`` goes back).  At the start there is no arrival edge: the robot takes
an arbitrary edge of the start vertex as its reference (slot 0 of the
robot's frame), and ``r`` counts from it.  Strategies are Python generators:
``gen = strategy.start(d0, rng)``; ``r = next(gen)``; then ``r = gen.send(d)``
with the degree ``d`` of the vertex reached.

* **BFT** (§3.1, Dudek et al.): iterative deepening breadth-first traversal
  from the start vertex.  Level ``L`` walks every non-backtracking path of
  length ``L`` (the start vertex's edges in order, then at every other vertex
  its edges except the one it was entered by, in counter-clockwise order) and
  returns along it; levels 1, 2, 3, ... forever.
* **BFET** (§3.2): BFT whose level-``L`` walks end, at every vertex reached
  (the start vertex for level 0), with the *ear sub-exploration*: for each
  edge ``e1`` of the vertex ``v`` (degree ``D``), (i) follow the ear that
  leaves on ``e1`` and turns ``r = +1`` at every vertex until the ``j``-th
  vertex of degree ``D`` (``k`` steps), and walk back; (ii) follow the
  opposite ear, leaving on the edge just before ``e1`` (``e2``) and turning
  ``r = -1``, for the same ``k`` steps, and walk back; (iii) ``j = 1, 2, ...``
  until the two degree traces are each other's reverse (both end at degree
  ``D``, and the first ``k - 1`` degrees of one are those of the other
  reversed).  The true face cycle through ``e1`` satisfies this at ``k`` =
  its length, so each sub-exploration ends.
* **LBE(p)** (§3.3): at a vertex of degree >= 3 take ``r = 1`` with
  probability ``p`` and ``r = 2`` otherwise; at degree 2 the edge that is not
  the reference (``r = 1``); at degree 1 go back (``r = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["BFT", "BFET", "LBE", "make_strategy", "explore", "Exploration", "STRATEGIES"]


# ---- BFT / BFET generators --------------------------------------------------------------------------------
def _walk_levels(level, D, is_root, cur, leaf):
    """Recursive level walk; ``leaf(D, cur)`` runs at every vertex reached by a length-``level`` path.

    ``cur`` is the robot's reference at this vertex in this vertex's frame
    (slot 0 = the edge it was first entered by).  Returns the final reference.
    """
    if level == 0:
        if leaf is None:
            return cur
        return (yield from leaf(D, cur))
    children = range(D) if is_root else range(1, D)
    for c in children:
        d = yield (c - cur) % D  # go to the child: entered by its slot 0
        cc = yield from _walk_levels(level - 1, d, False, 0, leaf)
        yield (0 - cc) % d  # back along the child's slot 0
        cur = c  # re-entered by the slot we left on
    return cur


def _backtrack(turns):
    """Walk back along a path whose intermediate turns were ``turns`` (thesis: reverse of r is -r)."""
    yield 0
    for s in reversed(turns):
        yield -s


def _ear_pair(D, c, cur):
    """Ear sub-exploration of edge slot ``c`` at a vertex of degree ``D`` (robot's reference ``cur``)."""
    j = 1
    while True:
        # (i) ear leaving on slot c, turning +1, until the j-th vertex of degree D
        a = [(yield (c - cur) % D)]
        seen = int(a[-1] == D)
        while seen < j:
            a.append((yield 1))
            seen += a[-1] == D
        k = len(a)
        yield from _backtrack([1] * (k - 1))
        cur = c
        # (ii) opposite ear leaving on slot c - 1, turning -1, for the same k steps
        b = [(yield (c - 1 - cur) % D)]
        while len(b) < k:
            b.append((yield -1))
        yield from _backtrack([-1] * (k - 1))
        cur = (c - 1) % D
        # (iii) the two traces read as one cycle through v?
        if b[-1] == D and all(a[i] == b[k - 2 - i] for i in range(k - 1)):
            return cur
        j += 1


def _ears(D, cur):
    for c in range(D):
        cur = yield from _ear_pair(D, c, cur)
    return cur


class _Levels:
    """Iterative deepening over levels ``first, first + 1, ...``; ``leaf`` runs at every vertex a level reaches."""

    first = 1
    leaf = None

    def start(self, d0: int, rng=None):
        cur, level = 0, self.first
        while True:
            cur = yield from _walk_levels(level, d0, True, cur, self.leaf)
            level += 1


@dataclass(frozen=True)
class BFT(_Levels):
    """Breadth-first traversal (iterative deepening over non-backtracking paths)."""

    name: str = "bft"


@dataclass(frozen=True)
class BFET(_Levels):
    """Breadth-first ears traversal: BFT with the ear sub-exploration at every vertex reached (from level 0)."""

    name: str = "bfet"
    first = 0
    leaf = staticmethod(_ears)


@dataclass(frozen=True)
class LBE:
    """Loop-based exploration with parameter p in (0, 1)."""

    p: float = 0.99
    name: str = "lbe"

    def __post_init__(self):
        if isinstance(self.p, bool) or not isinstance(self.p, (int, float)) or not (0.0 < float(self.p) < 1.0):
            raise ValueError(f"strategy.p must be in (0, 1) (exclusive), got {self.p!r}")

    def start(self, d0: int, rng=None):
        if rng is None:
            raise ValueError("LBE is stochastic: pass a numpy Generator rng")
        p = float(self.p)
        D = d0
        # draw uniforms in blocks (same stream as one-at-a-time draws)
        buf, k = rng.random(4096), 0
        while True:
            if D >= 3:
                if k == len(buf):
                    buf, k = rng.random(4096), 0
                r = 1 if buf[k] < p else 2
                k += 1
            elif D == 2:
                r = 1
            else:
                r = 0
            D = yield r


STRATEGIES = ("bft", "bfet", "lbe")


def make_strategy(name, p: float | None = None):
    """Strategy from a name ('bft', 'bfet', 'lbe') or a dict ``{name: lbe, p: 0.99}``."""
    if isinstance(name, dict):
        d = dict(name)
        extra = set(d) - {"name", "p"}
        if extra:
            raise ValueError(f"strategy: unknown key(s) {sorted(extra)} (allowed: name, p)")
        if "name" not in d:
            raise ValueError("strategy: missing 'name'")
        return make_strategy(d["name"], d.get("p", p))
    if isinstance(name, (BFT, BFET, LBE)):
        return name
    if not isinstance(name, str) or name.lower() not in STRATEGIES:
        raise ValueError(f"strategy.name must be one of {', '.join(STRATEGIES)}, got {name!r}")
    name = name.lower()
    if name == "bft":
        return BFT()
    if name == "bfet":
        return BFET()
    return LBE(0.99 if p is None else p)


def strategy_label(s) -> str:
    return f"LBE (p={s.p:g})" if isinstance(s, LBE) else s.name.upper()


# ---- the walk ----------------------------------------------------------------------------------------------
@dataclass
class Exploration:
    """One walk of a strategy through a world: what the robot sensed and did, and the truth.

    ``degrees[t]`` is the degree sensed after ``t`` moves (``t = 0..T``),
    ``actions[t]`` the action of move ``t + 1``; ``vertices`` / ``arrivals`` the
    true vertex and entering slot at each time (``arrivals[0]`` = the start
    reference slot).  ``coverage_step``: the move after which every edge had
    been traversed (None if never); ``node_coverage_step`` likewise for
    vertices.
    """

    world: object
    strategy: object
    degrees: list
    actions: list
    vertices: list
    arrivals: list
    coverage_step: int | None
    node_coverage_step: int | None
    meta: dict = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        return len(self.actions)

    @property
    def trace(self):
        """What the search sees: (degrees, actions)."""
        return self.degrees, self.actions

    def true_decisions(self):
        """Per move: the choice the true model makes (see ``hypotheses``): ('follow',), ('new',) or ('match', dart).

        Model vertices are numbered by first visit and their slot 0 is the slot
        they were first entered by (the start vertex: the start reference), so
        the true model's darts are determined by the walk alone.
        """
        w = self.world
        first = {}  # world vertex -> (model index, slot offset)
        moff = []  # model vertex -> dart offset
        acc = 0
        v0 = self.vertices[0]
        first[v0] = (0, self.arrivals[0])
        moff.append(acc)
        acc += w.deg[v0]
        traversed = set()
        out = []
        for t in range(1, len(self.vertices)):
            b = self.vertices[t]
            dart = w.off[b] + self.arrivals[t]
            eid = w.edge_id(dart)
            if eid in traversed:
                out.append(("follow",))
            elif b not in first:
                first[b] = (len(moff), self.arrivals[t])
                moff.append(acc)
                acc += w.deg[b]
                out.append(("new",))
            else:
                k, a0 = first[b]
                out.append(("match", moff[k] + (self.arrivals[t] - a0) % w.deg[b]))
            traversed.add(eid)
        return out

    def model_to_world(self):
        """World vertex and slot offset of each true-model vertex (first-visit order)."""
        order, seen = [], {}
        for t, v in enumerate(self.vertices):
            if v not in seen:
                seen[v] = len(order)
                order.append((v, self.arrivals[t], t))
        return order


def explore(
    world,
    strategy,
    *,
    rng: np.random.Generator,
    until: str = "coverage",
    steps: int | None = None,
    max_steps: int = 100_000,
    start: tuple[int, int] | None = None,
) -> Exploration:
    """Walk ``strategy`` through ``world``.

    ``until='coverage'``: stop at the move that completes edge coverage (or at
    ``max_steps``); ``until='steps'``: exactly ``steps`` moves.  ``start`` =
    (vertex, reference slot); default drawn from ``rng``.
    """
    strategy = make_strategy(strategy) if not hasattr(strategy, "start") else strategy
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if until not in ("coverage", "steps"):
        raise ValueError(f"until must be 'coverage' or 'steps', got {until!r}")
    if until == "steps":
        if not isinstance(steps, (int, np.integer)) or steps < 0:
            raise ValueError(f"steps must be a non-negative integer with until='steps', got {steps!r}")
        limit = int(steps)
    else:
        if not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
        limit = int(max_steps)
    if start is None:
        v = int(rng.integers(world.n))
        ref = int(rng.integers(world.deg[v]))
    else:
        v, ref = int(start[0]), int(start[1])
        if not (0 <= v < world.n and 0 <= ref < world.deg[v]):
            raise ValueError(f"start {start!r} is not a (vertex, slot) of the world")
    gen = strategy.start(world.deg[v], rng)
    degrees, actions, vertices, arrivals = [world.deg[v]], [], [v], [ref]
    m = world.m
    covered = set()
    vseen = {v}
    cov = node_cov = None if world.n > 1 else 0
    off, deg, alpha, owner = world.off, world.deg, world.alpha, world.owner
    eid = [world.edge_id(d) for d in range(world.n_darts)]
    r = next(gen)
    t = 0
    while t < limit:
        d = off[v] + (ref + r) % deg[v]
        e = alpha[d]
        v = owner[e]
        ref = e - off[v]
        t += 1
        actions.append(int(r))
        degrees.append(deg[v])
        vertices.append(v)
        arrivals.append(ref)
        if cov is None:
            covered.add(eid[d])
            if len(covered) == m:
                cov = t
                if until == "coverage":
                    break
        if node_cov is None:
            vseen.add(v)
            if len(vseen) == world.n:
                node_cov = t
        r = gen.send(deg[v])
    gen.close()
    return Exploration(
        world,
        strategy,
        degrees,
        actions,
        vertices,
        arrivals,
        cov,
        node_cov,
        meta={"start": (vertices[0], arrivals[0]), "until": until},
    )
