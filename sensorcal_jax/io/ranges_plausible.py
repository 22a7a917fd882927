"""A range reading beyond any plausible sensing range given the others: refused, naming the reading.

Distances obey the triangle inequality, so the other readings bound every reading: nodes i and j are at most
as far apart as the length of any path of readings from i to j.  A reading far above that bound cannot be a
noisy distance; it is a unit slip (millimetres for metres), a sentinel (999999 for "no reading") or a corrupt
value.  One such reading is not harmless: the Gaussian likelihood pulls the whole network apart to explain it
(issue 29: one reading of 1e6 on a 44-node network gave a mean error of 4e4 with every 90 % ellipse "covering").

The rule (:func:`check_plausible`): reading r_ij is refused when

    r_ij > plausible_ratio * (P_ij + median reading)

where P_ij is the length of a path from i to j through the readings (the shorter of the paths through two
landmarks per connected component: a first node, and the node farthest from it; two Dijkstra passes over the
reading graph, O(M log N), nothing N x N), and the median reading is the slack that keeps short readings with
additive noise away from the bound.  With ``area`` given (the prior box every node lies in) a reading is also
refused above ``plausible_ratio`` times the box's diagonal.  ``plausible_ratio`` (the loader keyword and the
pslp driver's ``data.plausible_ratio``; ``None`` turns the check off) is how far noise may stretch a reading
past what the others allow.  Its default, :data:`DEFAULT_PLAUSIBLE_RATIO` = 10, is set from the honest data:
the largest r_ij / (P_ij + median) over 80 simulated networks per model (8 to 204 nodes, dense and limited
range, directional or not) was 1.3 for the thesis' simulator (``gaussian_sqrt``, c = 1), 2.5 for
``gaussian_const`` sigma 10, 4.7 for ``gaussian_prop`` k = 0.5 and 6.3 for ``lognormal`` sigma_log = 0.5 (what
RSS ranging gives); the issue's reading of 1e6 on a 100 m network is 1e4 times it, a unit slip of x100 or a
sentinel such as 999999 is far above 10.  A precise sensor can tighten it (3 catches a x10 slip there).

Why an error and not robust down-weighting: the models are the thesis' likelihoods, with no outlier component,
so a down-weighted reading would be a different model than the one the run claims to sample; and a reading
1e4 times the path around it is not data to weigh but a fault the user can fix (set it to NaN, i.e. no
reading, or correct its unit) once the error has named it.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

__all__ = ["DEFAULT_PLAUSIBLE_RATIO", "check_plausible", "plausible_ratio_value"]

#: noise may stretch a reading to at most this many times the distance the other readings allow
DEFAULT_PLAUSIBLE_RATIO = 10.0


def plausible_ratio_value(v) -> float | None:
    """``v`` checked: None (no check) or a number >= 1."""
    if v is None:
        return None
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)) or not v >= 1:
        raise ValueError(f"plausible_ratio: must be None (no check) or a number >= 1, got {v!r}")
    return float(v)


def _path_bounds(n, pairs, readings):
    """(P (M,), via (M,)): per reading, the length of a path of readings between its two nodes through a
    landmark, and that landmark."""
    pos = readings > 0  # a 0 (censored) reading is no edge (scipy drops explicit zeros anyway)
    g = coo_matrix((readings[pos], (pairs[pos, 0], pairs[pos, 1])), shape=(n, n)).tocsr()
    _, comp = connected_components(g, directed=False)
    roots = np.unique(comp, return_index=True)[1]
    d1 = dijkstra(g, directed=False, indices=roots, min_only=True)
    order = np.lexsort((d1, comp))  # by component, then distance: the last of each component is the farthest
    last = np.r_[np.flatnonzero(comp[order][1:] != comp[order][:-1]), n - 1]
    far = order[last]
    d2 = dijkstra(g, directed=False, indices=far, min_only=True)
    i, j = pairs[:, 0], pairs[:, 1]
    b1, b2 = d1[i] + d1[j], d2[i] + d2[j]
    via = np.where(b1 <= b2, roots[comp[i]], far[comp[i]])
    return np.minimum(b1, b2), via


def _name(k, pairs, dense, directional):
    i, j = int(pairs[k, 0]), int(pairs[k, 1])
    if not dense:
        return f"readings: row {k} (pair {i} -> {j})"
    return f"ranges[{i}, {j}]" + ("" if directional else f" (= ranges[{j}, {i}])")


_FIX = (
    "a unit slip or a corrupt reading? set it to NaN (no reading) or correct it, or relax plausible_ratio "
    "(the loader keyword; data.plausible_ratio in the pslp config; null: no check)"
)


def check_plausible(n, pairs, readings, area, ratio, *, dense: bool, directional: bool) -> None:
    """ValueError naming the most implausible reading (module docstring for the rule), or None."""
    if ratio is None or readings.size == 0:
        return
    m = readings.size
    if area is not None:
        diag = float(np.hypot(*(area[1] - area[0])))
        over = np.flatnonzero(readings > ratio * diag)
        if over.size:
            k = int(over[np.argmax(readings[over])])
            raise ValueError(
                f"{_name(k, pairs, dense, directional)} = {readings[k]:.6g} is beyond any plausible sensing range: "
                f"the prior box 'area' {np.asarray(area).tolist()} has a diagonal of {diag:.4g}, and the reading is "
                f"more than plausible_ratio = {ratio:g} times that ({over.size} of {m} readings are); {_FIX}"
            )
    fin = readings[readings > 0]
    if fin.size < 2:
        return
    bound, via = _path_bounds(n, pairs, readings)
    med = float(np.median(fin))
    excess = readings / (ratio * (bound + med))
    over = np.flatnonzero(excess > 1)
    if not over.size:
        return
    k = int(over[np.argmax(excess[over])])
    i, j, v = int(pairs[k, 0]), int(pairs[k, 1]), int(via[k])
    others = [_name(int(x), pairs, dense, directional).split(" (=")[0] for x in over if x != k][:3]
    more = f" (also {', '.join(others)}{' ...' if over.size > 4 else ''})" if others else ""
    through = f" through node {v}" if v not in (i, j) else ""
    raise ValueError(
        f"{_name(k, pairs, dense, directional)} = {readings[k]:.6g} is beyond any plausible sensing range given "
        f"the other readings: they link node {i} to node {j} by a path{through} of length {bound[k]:.4g}, and the "
        f"reading is more than plausible_ratio = {ratio:g} times that plus the median reading {med:.4g} (a bound "
        f"of {ratio * (bound[k] + med):.4g}); {over.size} of {m} readings are over their bound{more}; {_FIX}"
    )
