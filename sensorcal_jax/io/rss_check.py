"""The checks of :meth:`sensorcal_jax.io.rss.RSSProblem.from_arrays`: arrays in, validated fields out.

Each check raises a ValueError that starts with the source (or "RSS data") and names the field, the
reading (its row and its two nodes) or the node.  The rules: ``docs/formats_rss.md``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["validate", "default_area", "unconnected_nodes", "check_max_rss_db", "DEFAULT_MAX_RSS_DB", "AREA_MARGIN"]

DEFAULT_MAX_RSS_DB = 30.0  # dB: above any transmit power of a sensor radio (1 W = 30 dBm)
AREA_MARGIN = 0.25  # the default prior box: the anchors' box grown on every side by this share of its larger side
ANCHOR_TOL = 1e-6  # anchors' truth vs their given positions, relative to max(1, |position|)
FRAME = (
    "with fewer than three non-collinear anchors the frame (translation, rotation and reflection) is not fixed "
    "by the data; mark at least three nodes that are not on one line as anchors, with their known positions"
)


def default_area(anchor_positions) -> np.ndarray:
    """[[xmin, ymin], [xmax, ymax]]: the bounding box of ``anchor_positions`` (B, 2) grown on every side by
    ``AREA_MARGIN`` (25%) of its larger side."""
    p = np.asarray(anchor_positions, float).reshape(-1, 2)
    lo, hi = p.min(0), p.max(0)
    m = AREA_MARGIN * float(np.max(hi - lo))
    return np.array([lo - m, hi + m])


def unconnected_nodes(n: int, tx, rx, anchors) -> np.ndarray:
    """Indices of the non-anchor nodes that are neither transmitter nor receiver of any reading."""
    has = np.zeros(n, bool)
    has[np.asarray(tx, np.int64)] = True
    has[np.asarray(rx, np.int64)] = True
    return np.flatnonzero(~has & ~np.asarray(anchors, bool))


def check_max_rss_db(v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or math.isnan(v):
        raise ValueError(f"max_rss_db: must be a number of dB (inf: no limit), got {v!r}")
    return float(v)


def _numeric(where, field, value, shape_text, ndim, kinds="iuf"):
    a = np.asarray(value)
    if a.dtype.kind not in kinds and not (a.size == 0 and a.dtype.kind == "f"):
        raise ValueError(f"{where}: {field}: must be a numeric array {shape_text}, got {a.dtype} values")
    if a.ndim != ndim:
        raise ValueError(f"{where}: {field}: expected shape {shape_text}, got {a.shape}")
    return a


def _names(where, names) -> tuple:
    if isinstance(names, (str, bytes)) or not hasattr(names, "__iter__"):
        raise ValueError(f"{where}: names: must be a sequence of node names (str), got {type(names).__name__}")
    names = tuple(names)
    seen, folded = {}, {}
    for k, n in enumerate(names):
        if not isinstance(n, str):
            raise ValueError(f"{where}: names: node {k} is {n!r} ({type(n).__name__}); names are strings")
        n = str(n)
        if not n or n != n.strip():
            raise ValueError(f"{where}: names: node {k} is {n!r}; names are non-empty, without surrounding spaces")
        if n in seen:
            raise ValueError(f"{where}: names: {n!r} is both node {seen[n]} and node {k}")
        if n.casefold() in folded:
            m = folded[n.casefold()]
            raise ValueError(
                f"{where}: names: {names[m]!r} (node {m}) and {n!r} (node {k}) differ only in case: probably the "
                "same node"
            )
        seen[n], folded[n.casefold()] = k, k
    if not names:
        raise ValueError(f"{where}: names: no nodes")
    return tuple(str(n) for n in names)


def _readings(where, names, tx, rx, rss_db, max_rss_db):
    n = len(names)
    idx = []
    for field, v in (("tx", tx), ("rx", rx)):
        a = _numeric(where, field, v, "(M,) of int node indices", 1, kinds="iu").astype(np.int64)
        bad = np.flatnonzero((a < 0) | (a >= n))
        if bad.size:
            k = int(bad[0])
            raise ValueError(f"{where}: {field}: reading {k} names node index {int(a[k])}, outside 0..{n - 1}")
        idx.append(a)
    tx, rx = idx
    rss = _numeric(where, "rss_db", rss_db, "(M,) of dB", 1).astype(np.float64)
    if not tx.shape == rx.shape == rss.shape:
        raise ValueError(f"{where}: tx, rx, rss_db: lengths differ ({tx.size}, {rx.size}, {rss.size})")
    about = lambda k: f"reading {k} ({names[tx[k]]!r} to {names[rx[k]]!r})"
    bad = np.flatnonzero(tx == rx)
    if bad.size:
        raise ValueError(f"{where}: rx: {about(int(bad[0]))} is a self-link; a node does not read itself")
    bad = np.flatnonzero(~np.isfinite(rss))
    if bad.size:
        raise ValueError(f"{where}: rss_db: {about(int(bad[0]))} is {rss[bad[0]]}; readings must be finite")
    bad = np.flatnonzero(rss > max_rss_db)
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"{where}: rss_db: {about(k)} is {rss[k]:g} dB, above max_rss_db = {max_rss_db:g} dB, above any "
            "transmit power: probably a unit mix-up (linear mW, an RSSI index, or a distance)"
        )
    return tx, rx, rss


def _anchors(where, names, anchors, anchor_positions):
    n = len(names)
    a = np.asarray(anchors)
    if a.shape != (n,):
        raise ValueError(f"{where}: anchors: expected shape ({n},) (one flag per node), got {a.shape}")
    if a.dtype.kind != "b" and not (a.dtype.kind in "iu" and np.all((a == 0) | (a == 1))):
        raise ValueError(f"{where}: anchors: must be booleans (one per node), got {a.dtype} values")
    a = a.astype(bool)
    ap = _numeric(where, "anchor_positions", anchor_positions, f"({n}, 2)", 2).astype(np.float64)
    if ap.shape != (n, 2):
        raise ValueError(f"{where}: anchor_positions: expected shape ({n}, 2), got {ap.shape}")
    bad = np.flatnonzero(a & ~np.all(np.isfinite(ap), axis=1))
    if bad.size:
        k = int(bad[0])
        raise ValueError(f"{where}: anchor_positions: anchor {names[k]!r} has no finite position ({ap[k].tolist()})")
    bad = np.flatnonzero(~a & ~np.all(np.isnan(ap), axis=1))
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"{where}: anchor_positions: node {names[k]!r} is not an anchor but has a position {ap[k].tolist()}; "
            "non-anchor rows are NaN (true positions go in truth)"
        )
    return a, ap


def _truth(where, names, truth, anchors, ap):
    if truth is None:
        return None
    n = len(names)
    t = _numeric(where, "truth", truth, f"({n}, 2)", 2).astype(np.float64)
    if t.shape != (n, 2):
        raise ValueError(f"{where}: truth: expected shape ({n}, 2), got {t.shape}")
    known = np.all(np.isfinite(t), axis=1)
    bad = np.flatnonzero(~known & ~np.all(np.isnan(t), axis=1))
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"{where}: truth: node {names[k]!r} has {t[k].tolist()}; a row is finite, or NaN NaN when not known"
        )
    off = np.where((anchors & known)[:, None], np.abs(t - np.where(anchors[:, None], ap, 0.0)), 0.0)
    bad = np.flatnonzero(np.any(off > ANCHOR_TOL * np.maximum(1.0, np.abs(np.nan_to_num(ap))), axis=1))
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"{where}: truth: anchor {names[k]!r} is at {t[k].tolist()} in truth but at {ap[k].tolist()} in "
            f"anchor_positions (they must agree within {ANCHOR_TOL:g})"
        )
    return t if known.any() else None


def _frame(where, names, anchors, ap, has):
    k, used = int(anchors.sum()), anchors & has
    listed = lambda m: [names[i] for i in np.flatnonzero(m)]
    if k < 3:
        raise ValueError(f"{where}: anchors: {k} anchor(s) {listed(anchors)}; {FRAME}")
    if used.sum() < 3:
        raise ValueError(
            f"{where}: anchors: only {int(used.sum())} of the {k} anchors have a reading (none for "
            f"{listed(anchors & ~has)}); {FRAME}"
        )
    p = ap[used]
    sv = np.linalg.svd(p - p.mean(0), compute_uv=False)
    if not sv[1] > 1e-9 * max(sv[0], 1e-300):
        raise ValueError(f"{where}: anchor_positions: the anchors {listed(used)} are collinear; {FRAME}")


def _area(where, names, area, anchors, ap):
    if area is None:
        return default_area(ap[anchors])
    a = _numeric(where, "area", area, "(2, 2) [[xmin, ymin], [xmax, ymax]]", 2).astype(np.float64)
    if a.shape != (2, 2) or not np.all(np.isfinite(a)) or np.any(a[1] <= a[0]):
        raise ValueError(
            f"{where}: area: expected [[xmin, ymin], [xmax, ymax]] finite with max > min, got {a.tolist()}"
        )
    bad = np.flatnonzero(anchors & np.any((ap < a[0]) | (ap > a[1]), axis=1))
    if bad.size:
        k = int(bad[0])
        raise ValueError(f"{where}: area: anchor {names[k]!r} at {ap[k].tolist()} lies outside {a.tolist()}")
    return a


def _frozen(a):
    if a is not None:
        a.setflags(write=False)
    return a


def validate(names, tx, rx, rss_db, anchors, anchor_positions, truth, area, source, allow_unconnected, max_rss_db):
    """The fields of an RSSProblem (all but ``source``), checked; see the module docstring."""
    where = source or "RSS data"
    max_rss_db = check_max_rss_db(max_rss_db)
    names = _names(where, names)
    tx, rx, rss = _readings(where, names, tx, rx, rss_db, max_rss_db)
    anchors, ap = _anchors(where, names, anchors, anchor_positions)
    truth = _truth(where, names, truth, anchors, ap)
    lonely = unconnected_nodes(len(names), tx, rx, anchors)
    if lonely.size and not allow_unconnected:
        raise ValueError(
            f"{where}: node(s) {[names[k] for k in lonely]} have no reading at all; "
            "allow_unconnected: true samples them from the prior box"
        )
    has = np.zeros(len(names), bool)
    has[tx], has[rx] = True, True
    _frame(where, names, anchors, ap, has)
    area = _area(where, names, area, anchors, ap)
    return dict(
        names=names,
        tx=_frozen(tx.copy()),
        rx=_frozen(rx.copy()),
        rss_db=_frozen(rss.copy()),
        anchors=_frozen(anchors.copy()),
        anchor_positions=_frozen(ap.copy()),
        truth=_frozen(None if truth is None else truth.copy()),
        area=_frozen(area.copy()),
        unconnected=tuple(names[k] for k in lonely),
    )
