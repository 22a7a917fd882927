"""Range data sets: validation at the boundary and the ``.npz`` file format.

Two forms, one file format (``np.savez``): *dense* (``ranges``, N x N) or *sparse* (``pairs``, ``readings``,
``n_nodes``, for large networks: nothing N x N is ever built); a file holds one of the two.  The full key
list, the rules and examples: ``docs/formats_ranges.md``.

Dense form:

=================  ========================================================
``ranges``         N x N float, ``ranges[i, j]`` = distance node i measured
                   to node j; NaN = no reading; diagonal ignored
``anchors``        int array of beacon indices (may be empty with a ``frame``)
``anchor_positions``  B x 2 float, the beacons' known positions
``positions``      optional N x 2 ground truth (used only for scoring)
``max_range``      optional float, sensing range (inf = unlimited)
``directional``    optional bool; True when r_ij and r_ji are separate readings
                   (default False: one reading per pair, matrix symmetric)
``area``           optional 2 x 2 [[xmin, ymin], [xmax, ymax]] prior box
=================  ========================================================

Sparse form (instead of ``ranges``; :mod:`sensorcal_jax.io.ranges_sparse`):

=================  ========================================================
``pairs``          M x 2 int, row k: node ``pairs[k, 0]`` measured node ``pairs[k, 1]``
``readings``       M float, the distance of row k (finite, >= 0; 0 = censored)
``n_nodes``        int N (node indices are 0..N-1)
=================  ========================================================

Each row is one independent reading; a pair listed twice is refused.  With ``directional=False`` an unordered
pair is listed once, in either orientation.  Every ``RangeProblem`` answers :meth:`RangeProblem.readings_coo`
(the counted readings as COO, for dense problems too); ``RangeProblem.ranges`` of a sparse problem is built on
request up to ``DENSE_LIMIT`` nodes and refused above.

``directional`` defaults to False, and then the matrix must be symmetric (each
pair one reading stored twice).  A file whose r_ij and r_ji differ must say
``directional=True``; silently treating a symmetric matrix as two readings per
pair would double-count the data.

A reading beyond any plausible sensing range given the others (more than ``plausible_ratio`` times the length
of a path of other readings between its two nodes, or than the ``area`` box's diagonal) is refused, naming it:
:mod:`sensorcal_jax.io.ranges_plausible` (the rule, and why an error rather than down-weighting).
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, field

import numpy as np

from .ranges_plausible import DEFAULT_PLAUSIBLE_RATIO, check_plausible, plausible_ratio_value
from .ranges_sparse import DENSE_LIMIT, coo_to_dense, dense_to_coo, validate_sparse_readings

__all__ = [
    "RangeProblem",
    "validate_range_data",
    "load_ranges",
    "save_ranges",
    "DENSE_LIMIT",
    "DEFAULT_PLAUSIBLE_RATIO",
]

_SPARSE_KEYS = {"pairs", "readings", "n_nodes"}
_KNOWN_KEYS = {"ranges", "anchors", "anchor_positions", "positions", "max_range", "directional", "area"} | _SPARSE_KEYS


@dataclass
class RangeProblem:
    """A validated range data set.  ``pairs`` (M, 2) / ``readings`` (M,): the counted readings, one independent
    reading per row (both forms); ``dense``: the N x N matrix of a dense file, None for a sparse one."""

    anchors: np.ndarray
    anchor_positions: np.ndarray
    positions: np.ndarray | None
    max_range: float
    directional: bool
    area: np.ndarray  # (2, 2) [[xmin, ymin], [xmax, ymax]]
    n_nodes: int
    pairs: np.ndarray
    readings: np.ndarray
    dense: np.ndarray | None = None
    _built: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def is_sparse(self) -> bool:
        return self.dense is None

    @property
    def ranges(self) -> np.ndarray:
        """The N x N matrix (NaN = no reading).  A sparse problem builds it on first use, up to DENSE_LIMIT nodes."""
        if self.dense is not None:
            return self.dense
        if self._built is None:
            n = self.n_nodes
            if n > DENSE_LIMIT:
                raise ValueError(
                    f"ranges: this sparse range problem has N = {n} nodes; its N x N matrix would take "
                    f"{n * n * 8 / 2**20:.0f} MiB (built only up to DENSE_LIMIT = {DENSE_LIMIT} nodes): use "
                    "problem.readings_coo() (pairs, readings) or the sparse-aware functions instead"
                )
            self._built = coo_to_dense(n, self.pairs, self.readings, self.directional)
        return self._built

    def readings_coo(self) -> tuple[np.ndarray, np.ndarray]:
        """(pairs (M, 2) int64, readings (M,)): every reading that counts, once (a symmetric dense matrix's
        upper-triangle entries)."""
        return self.pairs, self.readings

    @property
    def n_readings(self) -> int:
        return int(self.readings.shape[0])

    def to_dict(self, form: str | None = None) -> dict:
        """The data dict of the ``.npz`` format, in this problem's form or ``form`` ("dense" / "sparse")."""
        form = form or ("sparse" if self.is_sparse else "dense")
        if form not in ("dense", "sparse"):
            raise ValueError(f"form: must be 'dense' or 'sparse', got {form!r}")
        d = {
            "anchors": self.anchors,
            "anchor_positions": self.anchor_positions,
            "max_range": self.max_range,
            "directional": self.directional,
            "area": self.area,
        }
        if form == "dense":
            d["ranges"] = self.ranges
        else:
            d.update(pairs=self.pairs, readings=self.readings, n_nodes=np.int64(self.n_nodes))
        if self.positions is not None:
            d["positions"] = self.positions
        return d


def _float_array(name, value, ndim=None):
    kind = np.asarray(value).dtype.kind
    if kind not in "iuf":  # text, booleans, objects, complex numbers are not readings
        raise ValueError(f"{name}: must be a numeric array, got {np.asarray(value).dtype} values")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: not a numeric array ({e})") from None
    if ndim is not None and a.ndim != ndim:
        raise ValueError(f"{name}: expected a {ndim}-D array, got shape {a.shape}")
    return a


def validate_range_data(
    data: dict,
    *,
    symmetric_tol: float = 1e-6,
    allow_no_anchors: bool = False,
    plausible_ratio: float | None = DEFAULT_PLAUSIBLE_RATIO,
) -> RangeProblem:
    """Check a data dict (as loaded from ``.npz`` or made by the simulator).

    Raises ValueError naming the offending field.  ``plausible_ratio``: a reading more than this many times
    the distance the other readings (and ``area``) allow is refused (``io.ranges_plausible``); None: no check.
    """
    plausible_ratio = plausible_ratio_value(plausible_ratio)
    unknown = set(data) - _KNOWN_KEYS
    if unknown:
        raise ValueError(f"range data: unknown fields {sorted(unknown)}; allowed: {sorted(_KNOWN_KEYS)}")
    sparse = bool(_SPARSE_KEYS & set(data))
    if sparse and "ranges" in data:
        raise ValueError(
            f"range data: both the dense field 'ranges' and the sparse fields "
            f"{sorted(_SPARSE_KEYS & set(data))} given; a data set holds one form"
        )
    for req in ("anchors", "anchor_positions") if sparse else ("ranges", "anchors", "anchor_positions"):
        if req not in data:
            raise ValueError(
                f"range data: missing required field {req!r}"
                + (" (or the sparse form: pairs, readings, n_nodes)" if req == "ranges" else "")
            )
    directional = _directional(data)
    if sparse:
        n, pairs, readings = validate_sparse_readings(data, directional)
        return _finish(data, n, pairs, readings, None, directional, allow_no_anchors, plausible_ratio)
    r = _float_array("ranges", data["ranges"], 2)
    n = r.shape[0]
    if r.shape != (n, n):
        raise ValueError(f"ranges: must be square N x N, got shape {r.shape}")
    if n < 2:
        raise ValueError(f"ranges: need at least 2 nodes, got {n}")
    r = r.copy()
    np.fill_diagonal(r, np.nan)
    if np.any(np.isinf(r)):
        i, j = np.argwhere(np.isinf(r))[0]
        raise ValueError(f"ranges: infinite value at [{i}, {j}]; use NaN for 'no reading'")
    neg = np.isfinite(r) & (r < 0)
    if np.any(neg):
        i, j = np.argwhere(neg)[0]
        raise ValueError(f"ranges: negative distance {r[i, j]} at [{i}, {j}]")
    if not directional:
        fin = np.isfinite(r)
        pattern = fin != fin.T
        both = fin & fin.T
        diff = np.where(both, np.abs(r - np.where(both, r.T, 0.0)), 0.0)
        if np.any(pattern) or np.any(diff > symmetric_tol * np.maximum(1.0, np.abs(np.nan_to_num(r)))):
            if np.any(pattern):
                i, j = np.argwhere(pattern)[0]
                why = f"[{i}, {j}] is {'set' if fin[i, j] else 'NaN'} but [{j}, {i}] is {'set' if fin[j, i] else 'NaN'}"
            else:
                i, j = np.unravel_index(np.argmax(diff), diff.shape)
                why = f"|r[{i},{j}] - r[{j},{i}]| = {diff[i, j]:.4g}"
            raise ValueError(
                f"ranges: matrix is not symmetric ({why}); if each node took its own readings "
                f"(r_ij and r_ji independent) set directional=True"
            )
    pairs, readings = dense_to_coo(r, directional)
    return _finish(data, n, pairs, readings, r, directional, allow_no_anchors, plausible_ratio)


def _directional(data) -> bool:
    directional = np.asarray(data.get("directional", False))
    if directional.shape != () or directional.dtype.kind not in "biu" or directional.item() not in (0, 1):
        raise ValueError(f"directional: must be a boolean, got {data.get('directional')!r}")
    return bool(directional.item())


def _finish(data, n, pairs, readings, r, directional, allow_no_anchors, plausible_ratio) -> RangeProblem:
    """The fields both forms share (anchors, positions, max_range, area), checked against N and the readings."""
    try:
        anchors = np.asarray(data["anchors"]).reshape(-1)
        if anchors.dtype.kind not in "iuf" and anchors.size:
            raise ValueError
        if anchors.size and not np.all(np.mod(anchors, 1) == 0):
            raise ValueError
        anchors = anchors.astype(int)
    except (TypeError, ValueError):
        raise ValueError(f"anchors: must be integer node indices, got {data['anchors']!r}") from None
    if anchors.size and (anchors.min() < 0 or anchors.max() >= n):
        bad = anchors[(anchors < 0) | (anchors >= n)]
        raise ValueError(f"anchors: indices {bad.tolist()} out of range for N = {n} nodes")
    if len(np.unique(anchors)) != len(anchors):
        raise ValueError(f"anchors: duplicate indices in {anchors.tolist()}")
    if anchors.size == 0 and not allow_no_anchors:
        raise ValueError("anchors: no beacons given; use the beacon-free mode (frame: [a, b, c]) instead")
    if anchors.size:
        ap = _float_array("anchor_positions", data["anchor_positions"])
        if ap.shape != (anchors.size, 2):
            raise ValueError(
                f"anchor_positions: expected shape ({anchors.size}, 2) for {anchors.size} anchors, got {ap.shape}"
            )
    else:
        ap = np.zeros((0, 2))
    if not np.all(np.isfinite(ap)):
        raise ValueError("anchor_positions: contains NaN or inf")
    positions = None
    if data.get("positions") is not None:
        positions = _float_array("positions", data["positions"], 2)
        if positions.shape != (n, 2):
            raise ValueError(f"positions: expected shape ({n}, 2), got {positions.shape}")
        if not np.all(np.isfinite(positions)):
            raise ValueError("positions: contains NaN or inf")
    mr = data.get("max_range", np.inf)
    try:
        if np.asarray(mr).dtype.kind not in "iuf":
            raise ValueError
        mr_arr = np.asarray(mr, dtype=float)
        if mr_arr.shape != ():
            raise ValueError
        max_range = float(mr_arr)
    except (TypeError, ValueError):
        raise ValueError(f"max_range: must be a single positive number (inf = unlimited), got {mr!r}") from None
    if np.isnan(max_range) or max_range <= 0:
        raise ValueError(f"max_range: must be positive (inf = unlimited), got {max_range}")
    fin = readings if r is None else r[np.isfinite(r)]  # (a dense matrix's every entry, as before)
    if np.isfinite(max_range) and fin.size and fin.max() > 3 * max_range:
        raise ValueError(f"max_range: {max_range} but a reading of {fin.max():.4g} exists")
    if data.get("area") is not None:
        area = _float_array("area", data["area"])
        if area.shape != (2, 2) or not np.all(np.isfinite(area)) or np.any(area[1] <= area[0]):
            raise ValueError(f"area: expected [[xmin, ymin], [xmax, ymax]] with max > min, got {area.tolist()}")
        check_plausible(n, pairs, readings, area, plausible_ratio, dense=r is not None, directional=directional)
    else:
        check_plausible(n, pairs, readings, None, plausible_ratio, dense=r is not None, directional=directional)
        ref = ap if anchors.size else np.zeros((1, 2))
        reach = fin.max() if fin.size else 1.0
        if np.isfinite(max_range):
            reach = max(reach, max_range)
        area = np.array([ref.min(0) - reach, ref.max(0) + reach])
    if anchors.size and (np.any(ap < area[0]) or np.any(ap > area[1])):
        raise ValueError("anchor_positions: a beacon lies outside the prior area box")
    return RangeProblem(anchors, ap, positions, max_range, directional, area, int(n), pairs, readings, r)


def load_ranges(path: str | os.PathLike, **kw) -> RangeProblem:
    """Load and validate an ``.npz`` range data set (``kw``: :func:`validate_range_data`'s keywords); an error
    names the file and the field."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ValueError(f"data file {path!r} does not exist")

    if not os.path.isfile(path):
        raise ValueError(f"data file {path!r} is not a readable .npz archive: not a file")
    if not zipfile.is_zipfile(path):  # np.load would try to unpickle text and complain about pickles
        with open(path, "rb") as f:
            head = f.read(6)
        what = "a single .npy array" if head == b"\x93NUMPY" else "text or another format"
        raise ValueError(
            f"data file {path!r} is not a readable .npz archive (it is {what}; write one with "
            "np.savez(path, ranges=..., anchors=..., anchor_positions=...) or save_ranges)"
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {}
            for k in z.files:
                try:
                    data[k] = z[k]
                except ValueError as e:  # an object (pickled) array
                    raise ValueError(
                        f"data file {path!r} is not a readable .npz archive: field {k!r} holds "
                        f"pickled objects ({e}); store plain numeric arrays"
                    ) from None
    except ValueError:
        raise
    except Exception as e:  # zipfile.BadZipFile, OSError, a damaged member
        raise ValueError(f"data file {path!r} is not a readable .npz archive: {e}") from None
    try:
        return validate_range_data(data, **kw)
    except ValueError as e:
        raise ValueError(f"data file {path!r}: {e}") from None


def save_ranges(path, data, form: str | None = None) -> None:
    """Write a data dict or ``RangeProblem`` (validated first) to ``.npz``, in its own form or ``form``
    ("dense": the N x N ``ranges``; "sparse": ``pairs``, ``readings``, ``n_nodes``)."""
    prob = data if isinstance(data, RangeProblem) else validate_range_data(data, allow_no_anchors=True)
    np.savez(path, **{k: np.asarray(v) for k, v in prob.to_dict(form).items()})
