"""A range data set in the Ch.6 algorithm's terms (:func:`prepare_problem`), and the checks that the data fix a frame.

What the data must give (:func:`check_anchoring`, run by :func:`prepare_problem`): with beacons, at least three
that are not collinear (one or two leave the network free to rotate or reflect about them, so absolute errors are
meaningless: the run is refused, pointing at the beacon-free mode); every node must reach a beacon (in the
beacon-free mode a frame node) through readings.  A node with no reading at all, or a group of nodes connected to
no anchor, is named in the error; with ``settings.allow_unconnected`` they are sampled from their prior box instead.

Both data forms (dense and sparse, ``io/ranges.py``) are read through ``problem.readings_coo()``: the checks are a
connected-components pass over the sparse reading graph and the neighbour tables come from
``build_range_data_coo``, O(readings), never N x N (negative information alone needs the dense matrix).

``settings`` is a :class:`~sensorcal_jax.localization.range.settings.PSLPSettings` (only ``frame``,
``allow_unconnected``, ``negative_information`` and ``neg_width`` are read here).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ...io.ranges import DENSE_LIMIT, RangeProblem, validate_range_data
from ...models.range import RangeData, build_range_data, build_range_data_coo

__all__ = [
    "PreparedProblem",
    "prepare_problem",
    "frame_transform",
    "check_anchoring",
    "unconnected_nodes",
    "has_reading",
]


@dataclass
class PreparedProblem:
    """A problem in the algorithm's terms: fixed nodes, box prior, initial boxes."""

    problem: RangeProblem
    data: RangeData
    fixed: np.ndarray
    fixed_positions: np.ndarray  # (N, 2), valid where fixed
    lower: np.ndarray
    upper: np.ndarray
    coord_mask: np.ndarray
    truth: np.ndarray | None  # truth in the posterior's frame
    initial_active: np.ndarray
    unconnected: list = None  # nodes no reading links to an anchor (allow_unconnected): prior-box posterior


def frame_transform(positions: np.ndarray, frame) -> np.ndarray:
    """Express positions in the frame of (a, b, c): a at 0, b on +x, c with y > 0."""
    a, b, c = frame
    p = np.asarray(positions, float) - positions[a]
    ang = math.atan2(p[b, 1], p[b, 0])
    rot = np.array([[math.cos(-ang), -math.sin(-ang)], [math.sin(-ang), math.cos(-ang)]])
    p = p @ rot.T
    if p[c, 1] < 0:
        p[:, 1] = -p[:, 1]
    return p


def _named(nodes, limit=12) -> str:
    nodes = [int(i) for i in nodes]
    return ", ".join(map(str, nodes[:limit])) + (f" ... ({len(nodes)} in all)" if len(nodes) > limit else "")


def unconnected_nodes(problem, roots) -> tuple[np.ndarray, np.ndarray]:
    """(nodes with no reading at all, other nodes that no path of readings links to a node of ``roots``); the
    roots themselves (beacons, frame nodes) are never listed."""
    n = problem.n_nodes
    pairs, _ = problem.readings_coo()
    i, j = pairs[:, 0], pairs[:, 1]
    g = coo_matrix((np.ones(i.size, np.int8), (i, j)), shape=(n, n)).tocsr()
    has = np.zeros(n, bool)
    has[i] = True
    has[j] = True
    _, labels = connected_components(g, directed=False)
    roots = np.asarray(list(roots), int)
    reached = np.isin(labels, labels[roots])
    reached[roots] = True
    isolated = np.flatnonzero(~has & ~reached)
    cut = np.flatnonzero(~reached & has)
    return isolated, cut


def has_reading(problem, u: int, v: int) -> bool:
    """Whether a reading links nodes u and v (either direction), from the COO readings."""
    p, _ = problem.readings_coo()
    return bool(np.any(((p[:, 0] == u) & (p[:, 1] == v)) | ((p[:, 0] == v) & (p[:, 1] == u))))


def check_anchoring(problem, settings) -> list[int]:
    """ValueError unless the anchors fix a 2-D frame and every node reaches one through readings; returns the
    unconnected nodes (empty unless ``settings.allow_unconnected``, then they are warned about)."""
    if settings.frame is None:
        k = int(problem.anchors.size)
        if k < 3:
            why = "rotate about it (and reflect)" if k == 1 else "reflect across the line through them"
            raise ValueError(
                f"anchors: {k} beacon(s) (node {_named(problem.anchors)}) cannot fix a 2-D frame: the network could "
                f"{why}; it takes at least 3 non-collinear beacons.  With fewer, drop the beacons and use the "
                "beacon-free mode (algorithm.frame: [a, b, c], three nodes with readings between them), whose "
                "posterior is the shape in that frame"
            )
        ap = np.asarray(problem.anchor_positions, float)
        sv = np.linalg.svd(ap - ap.mean(0), compute_uv=False)
        if not sv[1] > 1e-9 * max(sv[0], 1e-300):
            raise ValueError(
                f"anchor_positions: the {k} beacons (nodes {_named(problem.anchors)}) are collinear: "
                "the network could reflect across their line; it takes 3 non-collinear beacons "
                "(or the beacon-free mode, algorithm.frame: [a, b, c])"
            )
        roots, what = problem.anchors, "beacon"
    else:
        roots, what = settings.frame, "frame node"
    isolated, cut = unconnected_nodes(problem, roots)
    if not isolated.size and not cut.size:
        return []
    parts = []
    if isolated.size:
        parts.append(f"node(s) {_named(isolated)} have no reading to any node")
    if cut.size:
        parts.append(f"node(s) {_named(cut)} are linked by readings to no {what}")
    msg = "ranges: " + "; ".join(parts)
    if not settings.allow_unconnected:
        raise ValueError(
            msg + "; their positions are not determined by the data (set algorithm.allow_unconnected: "
            "true to sample them from the prior box, i.e. report the prior box as their posterior)"
        )
    warnings.warn(msg + "; allow_unconnected: their posterior is the prior box (no data)", UserWarning, stacklevel=3)
    return sorted(int(i) for i in np.concatenate([isolated, cut]))


def prepare_problem(
    problem, settings, k_pad: int | None = None, lognormal: bool = False, kc_pad: int | None = None
) -> PreparedProblem:
    if isinstance(problem, dict):
        problem = validate_range_data(problem, allow_no_anchors=settings.frame is not None)
    n = problem.n_nodes
    if settings.frame is not None and max(settings.frame) >= n:
        raise ValueError(f"frame: node index out of range for N = {n}")
    unconnected = check_anchoring(problem, settings)
    fixed = np.zeros(n, bool)
    fixed_pos = np.zeros((n, 2))
    lower = np.tile(problem.area[0], (n, 1)).astype(float)
    upper = np.tile(problem.area[1], (n, 1)).astype(float)
    coord_mask = np.ones((n, 2))
    truth = problem.positions
    if settings.frame is not None:
        a, b, c = settings.frame
        if max(settings.frame) >= n:
            raise ValueError(f"frame: node index out of range for N = {n}")
        if problem.anchors.size:
            raise ValueError("frame: the beacon-free mode needs a data set without anchors")
        for u, v in ((a, b), (a, c), (b, c)):
            if not has_reading(problem, u, v):
                raise ValueError(f"frame: nodes {u} and {v} have no reading between them")
        # the frame's origin sits at node a: every node lies within a network diameter of it
        span = 1.5 * float(np.linalg.norm(problem.area[1] - problem.area[0]))
        lower[:] = -span
        upper[:] = span
        fixed[a] = True
        lower[b] = [0.0, 0.0]
        upper[b] = [span, 0.0]
        coord_mask[b] = [1.0, 0.0]
        lower[c, 1] = 0.0
        if truth is not None:
            truth = frame_transform(truth, settings.frame)
        initial_active = np.zeros(n, bool)
        initial_active[[a, b, c]] = True
    else:
        fixed[problem.anchors] = True
        fixed_pos[problem.anchors] = problem.anchor_positions
        initial_active = fixed.copy()
    lower[fixed] = fixed_pos[fixed]
    upper[fixed] = fixed_pos[fixed]
    max_range = problem.max_range if np.isfinite(problem.max_range) else None
    if settings.negative_information:  # every unmeasured pair: the dense matrix
        if problem.is_sparse and n > DENSE_LIMIT:
            raise ValueError(
                f"negative_information: scores every unmeasured pair (O(N^2)); not supported for a "
                f"sparse data set of N = {n} > {DENSE_LIMIT} nodes: set "
                "algorithm.negative_information: false"
            )
        data = build_range_data(
            problem.ranges,
            fixed,
            lower,
            upper,
            directional=problem.directional,
            max_range=max_range,
            negative_information=True,
            neg_width=settings.neg_width,
            coord_mask=coord_mask,
            k_pad=k_pad,
            kc_pad=kc_pad,
            lognormal=lognormal,
        )
    else:  # O(readings); the same RangeData as build_range_data (tests/test_sparse_ranges.py)
        data = build_range_data_coo(
            n,
            *problem.readings_coo(),
            fixed,
            lower,
            upper,
            max_range=max_range,
            neg_width=settings.neg_width,
            coord_mask=coord_mask,
            k_pad=k_pad,
            kc_pad=kc_pad,
            lognormal=lognormal,
        )
    return PreparedProblem(
        problem, data, fixed, fixed_pos, lower, upper, coord_mask, truth, initial_active, unconnected
    )
