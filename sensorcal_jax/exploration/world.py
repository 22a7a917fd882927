"""Embedded graph worlds (thesis Ch.5 §2): vertices, undirected edges, and the cyclic edge order.

A world is a connected, simple, undirected graph with a *rotation system*: at
every vertex the incident edges in counter-clockwise order.  For a drawn graph
the order comes from the vertex coordinates (angle of each edge).  The robot
senses the degree of the vertex it is at and counts edges relative to the edge
it arrived by, so the only structure it can ever learn is this rotation system.

Darts.  Edge slot ``i`` of vertex ``v`` (its i-th edge counter-clockwise from
``rotation[v][0]``) is the dart ``off[v] + i``; ``alpha[d]`` is the opposite
dart (the same edge seen from the other end), ``owner[d]`` the vertex.

Transition function (thesis §2, Fig. 5.1).  ``delta(v, ref, r)``: leave ``v`` by
the edge ``r`` slots counter-clockwise after the reference slot ``ref`` (the
edge the robot arrived by); returns the next vertex and the slot of the edge
by which it is entered there, which is the next reference.  The inverse
property of the thesis holds: after ``(w, a) = delta(v, ref, r)`` and
``(x, b) = delta(w, a, s)``, ``delta(w, b, -s) == (v, a)``.

JSON file (``world.json``)::

    {"nodes": {"a": [0.0, 0.0], "b": [1.0, 0.0], ...}, "edges": [["a", "b"], ...]}

Node ids may be strings or integers (JSON keys are strings; an edge may name a
node by the same string or by the integer it spells).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import networkx as nx
import numpy as np

from ..sim.planar_graphs import as_points, random_planar_graph

__all__ = ["EmbeddedGraph", "load_world", "save_world", "world_from_arrays", "random_world"]


@dataclass(eq=False)
class EmbeddedGraph:
    """Connected simple undirected graph with a rotation system (see module docstring).

    Build with :meth:`from_positions` (coordinates give the order),
    :meth:`from_rotation` (explicit counter-clockwise neighbour lists) or
    :func:`load_world`.  Vertices are ``0..n-1``; ``labels[v]`` is the
    original id.
    """

    rotation: tuple  # rotation[v] = tuple of neighbours, counter-clockwise
    positions: np.ndarray | None = None
    labels: tuple | None = None

    def __post_init__(self):
        rot = tuple(tuple(int(u) for u in r) for r in self.rotation)
        n = len(rot)
        if n < 2:
            raise ValueError(f"world must have at least 2 vertices and one edge, got {n} vertices")
        for v, r in enumerate(rot):
            for u in r:
                if not 0 <= u < n:
                    raise ValueError(f"world: vertex {self._name(v)} has neighbour index {u} out of range")
                if u == v:
                    raise ValueError(f"world is not simple: self-loop at vertex {self._name(v)}")
            if len(set(r)) != len(r):
                dup = next(u for u in r if r.count(u) > 1)
                raise ValueError(
                    f"world is not simple: more than one edge between {self._name(v)} and {self._name(dup)}"
                )
        for v, r in enumerate(rot):
            for u in r:
                if v not in rot[u]:
                    raise ValueError(
                        f"world: edge {self._name(v)}-{self._name(u)} appears in the rotation of "
                        f"{self._name(v)} but not of {self._name(u)}"
                    )
        object.__setattr__(self, "rotation", rot)
        if self.labels is None:
            self.labels = tuple(range(n))
        else:
            self.labels = tuple(self.labels)
            if len(self.labels) != n:
                raise ValueError(f"labels has {len(self.labels)} entries for {n} vertices")
        if self.positions is not None:
            self.positions = np.asarray(self.positions, dtype=float)
            if self.positions.shape != (n, 2):
                raise ValueError(f"positions must have shape ({n}, 2), got {self.positions.shape}")
        self.deg = tuple(len(r) for r in rot)
        off, acc = [], 0
        for d in self.deg:
            off.append(acc)
            acc += d
        self.off = tuple(off)
        self.owner = tuple(v for v in range(n) for _ in rot[v])
        slot = [{u: i for i, u in enumerate(r)} for r in rot]
        self.alpha = tuple(off[u] + slot[u][v] for v in range(n) for u in rot[v])
        self._check_connected()

    # ---- construction -------------------------------------------------------------------------------
    @classmethod
    def from_positions(cls, positions, edges, labels=None) -> EmbeddedGraph:
        """Rotation from coordinates: neighbours sorted counter-clockwise by edge angle, slot 0 = the first
        edge counter-clockwise from the +x axis (angle in [0, 2 pi))."""
        pos = as_points(positions, "positions")
        n = len(pos)
        names = tuple(labels) if labels is not None else tuple(range(n))
        if len(np.unique(pos, axis=0)) != n:
            seen = {}
            for v, p in enumerate(map(tuple, pos)):
                if p in seen:
                    raise ValueError(f"world: nodes {names[seen[p]]!r} and {names[v]!r} have the same position {p}")
                seen[p] = v
        e = np.asarray(edges)
        if e.size == 0:
            raise ValueError("world has no edges")
        if e.ndim != 2 or e.shape[1] != 2:
            raise ValueError(f"edges must be a list of [a, b] pairs, got shape {e.shape}")
        nbrs = [[] for _ in range(n)]
        seen_e = set()
        for a, b in e.tolist():
            a, b = int(a), int(b)
            if not (0 <= a < n and 0 <= b < n):
                raise ValueError(f"edge [{a}, {b}] names a vertex outside 0..{n - 1}")
            if a == b:
                raise ValueError(f"world is not simple: self-loop at node {names[a]!r}")
            key = (min(a, b), max(a, b))
            if key in seen_e:
                raise ValueError(f"world is not simple: edge {names[a]!r}-{names[b]!r} listed twice")
            seen_e.add(key)
            nbrs[a].append(b)
            nbrs[b].append(a)
        rot = []
        for v in range(n):
            ang = [math.atan2(pos[u, 1] - pos[v, 1], pos[u, 0] - pos[v, 0]) % (2 * math.pi) for u in nbrs[v]]
            order = sorted(range(len(ang)), key=lambda k: ang[k])
            for k1, k2 in zip(order, order[1:] + order[:1]):
                gap = (ang[k2] - ang[k1]) % (2 * math.pi)
                if k1 != k2 and min(gap, 2 * math.pi - gap) < 1e-12:
                    raise ValueError(
                        f"world: edges {names[v]!r}-{names[nbrs[v][k1]]!r} and "
                        f"{names[v]!r}-{names[nbrs[v][k2]]!r} leave in the same direction; "
                        f"the cyclic edge order is undefined"
                    )
            rot.append(tuple(nbrs[v][k] for k in order))
        return cls(tuple(rot), pos, names)

    @classmethod
    def from_rotation(cls, rotation, positions=None, labels=None) -> EmbeddedGraph:
        return cls(tuple(tuple(r) for r in rotation), positions, labels)

    def _name(self, v):
        return self.labels[v] if self.labels is not None and v < len(self.labels) else v

    def _check_connected(self):
        n = len(self.rotation)
        seen = {0}
        stack = [0]
        while stack:
            v = stack.pop()
            for u in self.rotation[v]:
                if u not in seen:
                    seen.add(u)
                    stack.append(u)
        if len(seen) != n:
            missing = [self._name(v) for v in range(n) if v not in seen][:5]
            raise ValueError(f"world is not connected: node(s) {missing} unreachable from {self._name(0)!r}")

    # ---- queries --------------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.rotation)

    @property
    def m(self) -> int:
        return len(self.alpha) // 2

    @property
    def n_darts(self) -> int:
        return len(self.alpha)

    @property
    def edge_ratio(self) -> float:
        return self.m / self.n

    def edges(self) -> list[tuple[int, int]]:
        return sorted((v, u) for v in range(self.n) for u in self.rotation[v] if v < u)

    def edge_id(self, dart: int) -> int:
        """Index of the undirected edge of ``dart`` in ``edges()``."""
        if not hasattr(self, "_eid"):
            idx = {e: k for k, e in enumerate(self.edges())}
            self._eid = tuple(
                idx[(min(self.owner[d], self.owner[self.alpha[d]]), max(self.owner[d], self.owner[self.alpha[d]]))]
                for d in range(self.n_darts)
            )
        return self._eid[dart]

    def delta(self, v: int, ref: int, r: int) -> tuple[int, int]:
        """Transition function: from ``v`` (entered by slot ``ref``) leave by slot ``ref + r`` (mod degree).

        Returns ``(next vertex, slot of the entering edge there)``.
        """
        d = self.off[v] + (ref + r) % self.deg[v]
        e = self.alpha[d]
        u = self.owner[e]
        return u, e - self.off[u]

    def genus(self) -> int:
        """Genus of the rotation system's surface (0 = planar embedding), from Euler's formula."""
        return (2 - self.n + self.m - self.n_faces()) // 2

    def faces(self) -> list[list[int]]:
        """Face boundaries as dart cycles (face walk: along a dart, then the next slot counter-clockwise)."""
        seen = [False] * self.n_darts
        out = []
        for d0 in range(self.n_darts):
            if seen[d0]:
                continue
            f, d = [], d0
            while not seen[d]:
                seen[d] = True
                f.append(d)
                e = self.alpha[d]
                u = self.owner[e]
                d = self.off[u] + (e - self.off[u] + 1) % self.deg[u]
            out.append(f)
        return out

    def n_faces(self) -> int:
        return len(self.faces())

    def mirror(self) -> EmbeddedGraph:
        """The mirror image (every rotation reversed): what a robot with the opposite sense of turning sees."""
        return EmbeddedGraph(
            tuple(tuple(reversed(r)) for r in self.rotation),
            None if self.positions is None else self.positions * np.array([-1.0, 1.0]),
            self.labels,
        )

    def relabel(self, perm) -> EmbeddedGraph:
        """Same embedded graph with vertex v renamed perm[v] (rotations preserved)."""
        perm = list(perm)
        if sorted(perm) != list(range(self.n)):
            raise ValueError("perm must be a permutation of 0..n-1")
        rot = [None] * self.n
        for v, r in enumerate(self.rotation):
            rot[perm[v]] = tuple(perm[u] for u in r)
        pos = None
        if self.positions is not None:
            pos = np.empty_like(self.positions)
            pos[perm] = self.positions
        lab = [None] * self.n
        for v in range(self.n):
            lab[perm[v]] = self.labels[v]
        return EmbeddedGraph(tuple(rot), pos, tuple(lab))

    def to_networkx(self):
        g = nx.Graph()
        for v in range(self.n):
            g.add_node(v, label=self.labels[v], **({} if self.positions is None else {"pos": tuple(self.positions[v])}))
        g.add_edges_from(self.edges())
        return g

    def to_dict(self) -> dict:
        if self.positions is None:
            raise ValueError("world has no positions; world.json needs node coordinates")
        lab = [str(x) for x in self.labels]
        return {
            "nodes": {lab[v]: [float(self.positions[v, 0]), float(self.positions[v, 1])] for v in range(self.n)},
            "edges": [[lab[a], lab[b]] for a, b in self.edges()],
        }

    def __repr__(self):
        return f"EmbeddedGraph(n={self.n}, m={self.m}, genus={self.genus()})"


def world_from_arrays(positions, edges) -> EmbeddedGraph:
    """World from ``random_planar_graph`` output (or any positions + undirected edge list)."""
    return EmbeddedGraph.from_positions(positions, edges)


def _world_from_dict(d, where="world") -> EmbeddedGraph:
    if not isinstance(d, dict):
        raise ValueError(f"{where}: top level must be a mapping with 'nodes' and 'edges'")
    extra = set(d) - {"nodes", "edges"}
    if extra:
        raise ValueError(f"{where}: unknown key(s) {sorted(extra)} (allowed: nodes, edges)")
    for k in ("nodes", "edges"):
        if k not in d:
            raise ValueError(f"{where}: missing key {k!r}")
    nodes = d["nodes"]
    if not isinstance(nodes, dict) or not nodes:
        raise ValueError(f"{where}: 'nodes' must be a non-empty mapping id -> [x, y]")
    ids = list(nodes)
    index = {}
    for k, nid in enumerate(ids):
        index[str(nid)] = k
    pos = []
    for nid in ids:
        p = nodes[nid]
        if (
            not isinstance(p, (list, tuple))
            or len(p) != 2
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in p)
        ):
            raise ValueError(f"{where}: nodes[{nid!r}] must be [x, y] numbers, got {p!r}")
        if not all(math.isfinite(float(x)) for x in p):
            raise ValueError(f"{where}: nodes[{nid!r}] must be finite [x, y] numbers, got {p!r}")
        pos.append([float(p[0]), float(p[1])])
    edges = d["edges"]
    if not isinstance(edges, list):
        raise ValueError(f"{where}: 'edges' must be a list of [a, b] pairs")
    e = []
    for k, pair in enumerate(edges):
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise ValueError(f"{where}: edges[{k}] must be a pair [a, b], got {pair!r}")
        ab = []
        for x in pair:
            if str(x) not in index:
                raise ValueError(f"{where}: edges[{k}] names unknown node {x!r}")
            ab.append(index[str(x)])
        e.append(ab)
    labels = tuple(str(x) for x in ids)
    return EmbeddedGraph.from_positions(np.array(pos), np.array(e, dtype=int).reshape(-1, 2), labels)


def load_world(path: str | os.PathLike) -> EmbeddedGraph:
    """Read a ``world.json`` (see module docstring); ValueError naming the problem on bad input."""
    path = os.fspath(path)
    where = f"world file {path!r}"

    def no_duplicates(pairs):  # json keeps the last of two equal keys silently: a node defined twice
        keys = [k for k, _ in pairs]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise ValueError(f"{where}: key(s) {dup} appear more than once in one mapping")
        return dict(pairs)

    try:
        with open(path, encoding="utf-8-sig") as f:  # (a BOM is skipped)
            d = json.load(f, object_pairs_hook=no_duplicates)
    except FileNotFoundError:
        raise ValueError(f"{where} does not exist") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{where} is not valid JSON: {e}") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{where} is not UTF-8 text: {e}") from None
    except RecursionError:
        raise ValueError(f"{where}: nested too deeply") from None
    except OSError as e:
        raise ValueError(f"{where} cannot be read: {e}") from None
    return _world_from_dict(d, where=where)


def save_world(path: str | os.PathLike, world: EmbeddedGraph) -> None:
    with open(path, "w") as f:
        json.dump(world.to_dict(), f, indent=1)


def random_world(n_nodes: int, edge_ratio: float, *, seed: int | None = None, rng=None) -> EmbeddedGraph:
    """Random planar world: connected Delaunay sub-graph (``sensorcal_jax.sim.planar_graphs``) with its embedding."""
    if rng is None:
        if seed is None:
            raise ValueError("random_world needs an explicit seed or rng")
        rng = np.random.default_rng(seed)
    return world_from_arrays(*random_planar_graph(n_nodes, edge_ratio=edge_ratio, rng=rng))
