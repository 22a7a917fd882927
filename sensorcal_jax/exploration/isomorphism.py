"""Isomorphism of embedded graphs (rotation systems), by canonical codes.

Two connected embedded graphs are isomorphic *as embedded graphs* when a
vertex bijection maps edges to edges and preserves every vertex's cyclic edge
order (orientation-preserving; ``reflection=True`` also accepts the mirror
image).  A rotation system with a chosen root dart has a unique
breadth-first labelling: start at the root's vertex, list its slots
counter-clockwise from the root slot, number each neighbour when first seen and
enter it by the slot it was reached from.  The list of
``(degree, neighbour numbers in slot order)`` over vertices in label order is
the *rooted code*; for simple graphs it determines the rooted map, so two maps
are isomorphic iff the code of one from a fixed dart equals the code of the
other from some dart: O(E) per root, O(E^2) in all, against exponential
worst-cases for plain graph isomorphism.  The minimum code over all roots is a
canonical form, usable as a hash key.  Dangling (unexplored) slots of partial
models are coded as -1, so the same functions compare hypotheses.

Every function here takes any object with the dart arrays ``off``, ``deg``,
``alpha`` (opposite dart, -1 = dangling) and ``owner``: an
:class:`~sensorcal_jax.exploration.world.EmbeddedGraph` or a hypothesis
:class:`~sensorcal_jax.exploration.hypotheses.Model`.
"""

from __future__ import annotations

import networkx as nx

__all__ = ["rooted_code", "canonical_form", "is_isomorphic", "WorldMatcher", "dart_digraph"]


def rooted_code(g, root: int, target: tuple | None = None):
    """Rooted code of ``g`` from dart ``root``; with ``target``, return whether it equals ``target`` (early exit)."""
    off, deg, alpha, owner = g.off, g.deg, g.alpha, g.owner
    v0 = owner[root]
    label = {v0: 0}
    order = [v0]
    start = [root - off[v0]]
    code = []
    app = code.append
    i = 0
    tl = len(target) if target is not None else 0
    while i < len(order):
        v = order[i]
        s = start[i]
        D = deg[v]
        o = off[v]
        app(D)
        if target is not None and (len(code) > tl or target[len(code) - 1] != D):
            return False
        for k in range(D):
            e = alpha[o + (s + k) % D]
            if e < 0:
                lu = -1
            else:
                u = owner[e]
                lu = label.get(u)
                if lu is None:
                    lu = len(order)
                    label[u] = lu
                    order.append(u)
                    start.append(e - off[u])
            app(lu)
            if target is not None and (len(code) > tl or target[len(code) - 1] != lu):
                return False
        i += 1
    if target is not None:
        return len(code) == tl
    return tuple(code)


def _n_vertices(g):
    return len(g.off) if not hasattr(g, "nv") else g.nv


def canonical_form(g) -> tuple:
    """Minimum rooted code over all darts: equal iff isomorphic (orientation-preserving). O(E^2)."""
    n_darts = len(g.alpha)
    if n_darts == 0:
        return (0,)
    return min(rooted_code(g, d) for d in range(n_darts))


def _invariants(g):
    degs = sorted(g.deg[: _n_vertices(g)])
    dang = sum(1 for e in g.alpha if e < 0)
    return len(degs), len(g.alpha), dang, tuple(degs)


def is_isomorphic(a, b, reflection: bool = False) -> bool:
    """Whether two connected embedded graphs (or partial models) are isomorphic as embedded graphs."""
    if _invariants(a) != _invariants(b):
        return False
    if len(a.alpha) == 0:
        return True
    # root a at a dart of its rarest degree: fewest candidate roots in b
    cnt = {}
    for v in range(_n_vertices(a)):
        cnt[a.deg[v]] = cnt.get(a.deg[v], 0) + 1
    dmin = min((d for d in cnt if d > 0), key=lambda d: (cnt[d], d))
    va = next(v for v in range(_n_vertices(a)) if a.deg[v] == dmin)
    code = rooted_code(a, a.off[va])
    for d in range(len(b.alpha)):
        if b.deg[b.owner[d]] == dmin and rooted_code(b, d, code):
            return True
    if reflection:
        return is_isomorphic(a, _Mirror(b), reflection=False)
    return False


class _Mirror:
    """Dart arrays of the mirror image of ``g`` (every rotation reversed) without copying ``g``'s class."""

    def __init__(self, g):
        n = _n_vertices(g)
        self.off = list(g.off[:n])
        self.deg = list(g.deg[:n])
        self.owner = list(g.owner)
        # slot i of v in the mirror is slot (-i) mod deg of v in g
        perm = [0] * len(g.alpha)
        for v in range(n):
            o, D = g.off[v], g.deg[v]
            for i in range(D):
                perm[o + i] = o + (-i) % D
        self.alpha = [0] * len(g.alpha)
        for d in range(len(g.alpha)):
            e = g.alpha[perm[d]]
            self.alpha[d] = -1 if e < 0 else perm[e]


class WorldMatcher:
    """Fast repeated test "is this model isomorphic to the world?".

    Precomputes the world's rooted codes from all 2m darts (O(E^2) once); each
    query is then one O(E) code of the model plus a set lookup.
    """

    def __init__(self, world, reflection: bool = False):
        self.n, self.n_darts = world.n, world.n_darts
        self.degrees = tuple(sorted(world.deg))
        self.codes = {rooted_code(world, d) for d in range(world.n_darts)}
        if reflection:
            m = _Mirror(world)
            self.codes |= {rooted_code(m, d) for d in range(world.n_darts)}

    def matches(self, model) -> bool:
        nv = _n_vertices(model)
        if nv != self.n or len(model.alpha) != self.n_darts:
            return False
        if any(e < 0 for e in model.alpha):
            return False
        if tuple(sorted(model.deg[:nv])) != self.degrees:
            return False
        return rooted_code(model, 0) in self.codes


def dart_digraph(g):
    """Independent oracle: the map as a networkx DiGraph on darts.

    Arcs ``d -> sigma(d)`` (next slot counter-clockwise at the same vertex,
    ``kind='rot'``) and ``d -> alpha(d)`` (opposite dart, ``kind='rev'``).  Two
    closed maps are orientation-preservingly isomorphic iff these coloured
    digraphs are isomorphic (a map is the pair of permutations sigma, alpha on
    its darts).  Dangling darts get a self-arc of kind ``'dangling'``.
    """
    G = nx.DiGraph()
    n = _n_vertices(g)
    G.add_nodes_from(range(len(g.alpha)))
    for v in range(n):
        o, D = g.off[v], g.deg[v]
        for i in range(D):
            d = o + i
            s = o + (i + 1) % D
            if D > 1:
                G.add_edge(d, s, kind="rot")
            e = g.alpha[d]
            if e < 0:
                G.add_edge(d, d, kind="dangling")
            else:
                G.add_edge(d, e, kind="rev")
    return G
