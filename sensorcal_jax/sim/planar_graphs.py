"""Random planar graph worlds: connected sub-graphs of a Delaunay triangulation.

Thesis Ch.5 §5: "randomly generated planar graphs produced by selecting a
connected sub-graph of the Delaunay triangulation of a set of random points".
The same generator serves the Ch.3 topology simulator (sensor networks whose
traffic paths are planar), so it returns plain arrays and nothing
exploration-specific:

    pos, edges = random_planar_graph(10, edge_ratio=1.4, rng=np.random.default_rng(0))
    # pos: (n, 2) float, edges: (m, 2) int with edges[:, 0] < edges[:, 1], rows sorted

The edges are undirected; a caller that wants directed edges takes both
orientations (``np.vstack([edges, edges[:, ::-1]])``) or picks one per edge.

Construction: points uniform in ``[0, area]^2`` (or given), Delaunay edges
(scipy), the edges in a uniformly random order, a spanning tree by Kruskal on
that order (a minimum spanning tree for i.i.d. uniform edge weights), then the
remaining Delaunay edges in the same random order until the target count.  The
straight-line drawing is planar, so the vertex coordinates define a planar
rotation system (cyclic edge order around each vertex).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay

__all__ = ["as_points", "delaunay_edges", "random_planar_graph", "spanning_subgraph"]


def _as_rng(rng=None, seed=None) -> np.random.Generator:
    if rng is not None and seed is not None:
        raise ValueError("give rng or seed, not both")
    if rng is None:
        if seed is None:
            raise ValueError("random_planar_graph needs an explicit rng (numpy Generator) or seed")
        return np.random.default_rng(seed)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def as_points(points, name: str = "points") -> np.ndarray:
    """``points`` as an (n, 2) float array of finite coordinates; ValueError naming ``name`` otherwise."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"{name} must be finite")
    return pts


def delaunay_edges(points) -> np.ndarray:
    """Undirected edges of the Delaunay triangulation of ``points`` (n x 2), as sorted (m, 2) int rows i < j.

    Two points give their one edge; three or more collinear points (no
    triangulation) give the path along the line.
    """
    pts = as_points(points)
    n = len(pts)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    if len(np.unique(pts, axis=0)) != n:
        raise ValueError("points must be distinct")
    if n == 2:
        return np.array([[0, 1]], dtype=np.int64)
    centred = pts - pts.mean(0)
    if np.linalg.matrix_rank(centred, tol=1e-12 * max(1.0, np.abs(centred).max())) < 2:
        order = np.lexsort((pts[:, 1], pts[:, 0]))
        e = np.sort(np.stack([order[:-1], order[1:]], 1), axis=1)
        return e[np.lexsort((e[:, 1], e[:, 0]))].astype(np.int64)

    tri = Delaunay(pts)
    s = tri.simplices
    e = np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [0, 2]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    return e.astype(np.int64)


def spanning_subgraph(n_nodes: int, candidate_edges, n_edges: int, rng: np.random.Generator) -> np.ndarray:
    """A connected spanning sub-graph of the graph (n_nodes, candidate_edges) with exactly ``n_edges`` edges.

    Random spanning tree (Kruskal on a uniformly random edge order) plus the
    next ``n_edges - (n_nodes - 1)`` non-tree edges of the same order.  Raises
    ValueError when the candidate graph is disconnected or has too few edges.
    """
    cand = np.asarray(candidate_edges, dtype=np.int64).reshape(-1, 2)
    if not isinstance(n_edges, (int, np.integer)) or n_edges < n_nodes - 1:
        raise ValueError(
            f"n_edges must be an integer >= n_nodes - 1 = {n_nodes - 1} for a connected graph, got {n_edges!r}"
        )
    if n_edges > len(cand):
        raise ValueError(f"n_edges = {n_edges} exceeds the {len(cand)} candidate edges")
    parent = list(range(n_nodes))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    order = rng.permutation(len(cand))
    tree, rest = [], []
    for k in order:
        a, b = int(cand[k, 0]), int(cand[k, 1])
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
            tree.append(k)
        else:
            rest.append(k)
    if len(tree) != n_nodes - 1:
        raise ValueError("candidate edges do not connect all nodes")
    chosen = np.array(tree + rest[: n_edges - len(tree)], dtype=np.int64)
    e = np.sort(cand[chosen], axis=1) if len(chosen) else np.zeros((0, 2), np.int64)
    return e[np.lexsort((e[:, 1], e[:, 0]))]


def random_planar_graph(
    n_nodes: int,
    n_edges: int | None = None,
    *,
    edge_ratio: float | None = None,
    rng: np.random.Generator | None = None,
    seed: int | None = None,
    area: float = 1.0,
    points=None,
    max_tries: int = 200,
) -> tuple[np.ndarray, np.ndarray]:
    """Random connected planar graph: ``(positions (n, 2), edges (m, 2))``.

    Exactly one of ``n_edges`` and ``edge_ratio`` (m = round(edge_ratio * n)).
    ``points`` fixes the vertex positions; otherwise they are uniform in
    ``[0, area]^2`` and re-drawn (up to ``max_tries`` times) when their
    triangulation has fewer than m edges (a triangulation of n points in
    general position has 3n - 3 - h edges, h = points on the convex hull).
    Seeded: pass a numpy Generator ``rng`` or an int ``seed``.
    """
    if not isinstance(n_nodes, (int, np.integer)) or n_nodes < 1:
        raise ValueError(f"n_nodes must be a positive integer, got {n_nodes!r}")
    n_nodes = int(n_nodes)
    if (n_edges is None) == (edge_ratio is None):
        raise ValueError("give exactly one of n_edges and edge_ratio")
    if edge_ratio is not None:
        if not np.isfinite(edge_ratio) or edge_ratio <= 0:
            raise ValueError(f"edge_ratio must be a positive number, got {edge_ratio!r}")
        n_edges = int(round(float(edge_ratio) * n_nodes))
    if not isinstance(n_edges, (int, np.integer)):
        raise ValueError(f"n_edges must be an integer, got {n_edges!r}")
    n_edges = int(n_edges)
    if n_edges < n_nodes - 1:
        raise ValueError(f"n_edges = {n_edges} < n_nodes - 1 = {n_nodes - 1}: the graph cannot be connected")
    max_planar = {1: 0, 2: 1}.get(n_nodes, 3 * n_nodes - 6)
    if n_edges > max_planar:
        raise ValueError(f"n_edges = {n_edges} exceeds the planar maximum {max_planar} for {n_nodes} nodes")
    if not (np.isfinite(area) and area > 0):
        raise ValueError(f"area must be positive, got {area!r}")
    rng = _as_rng(rng, seed)
    if points is not None:
        pos = np.asarray(points, dtype=float)
        if pos.shape != (n_nodes, 2):
            raise ValueError(f"points must have shape ({n_nodes}, 2), got {pos.shape}")
        cand = delaunay_edges(pos)
        if len(cand) < n_edges:
            raise ValueError(
                f"the Delaunay triangulation of the given points has {len(cand)} edges < n_edges = {n_edges}"
            )
        return pos, spanning_subgraph(n_nodes, cand, n_edges, rng)
    for _ in range(max_tries):
        pos = rng.uniform(0.0, area, size=(n_nodes, 2))
        cand = delaunay_edges(pos)
        if len(cand) >= n_edges:
            return pos, spanning_subgraph(n_nodes, cand, n_edges, rng)
    raise ValueError(
        f"no point set out of {max_tries} draws had a triangulation with {n_edges} edges; lower edge_ratio / n_edges"
    )
