"""RSS (received signal strength) data: one validated object, :class:`RSSProblem`, and a folder of CSV files.

Every loader and the simulator build the object through :meth:`RSSProblem.from_arrays`, which checks it
(shapes, dtypes, finite values, indices, anchors fixing the frame, the prior box).  The folder format:

=============  ================================================================================
``links.csv``  header ``from,to,rss_db`` (any order): one reading per row, in dB (dBm, or dB relative
               to the transmit power); several rows of one directed link are repeats, all kept
``nodes.csv``  header ``node,x,y,anchor``: one row per node, in index order; ``anchor`` is 1/0,
               true/false or yes/no (any case); ``x``, ``y`` given for anchors, blank for the others
``truth.csv``  optional, header ``node,x,y``: true positions (scoring only), any subset of the nodes
``area.csv``   optional, header ``xmin,ymin,xmax,ymax``, one row: the prior box of the unknown nodes
               (default: the anchors' bounding box grown on every side by 25% of its larger side)
=============  ================================================================================

Fields are stripped of surrounding white space; blank lines are skipped.  Anything else is a ValueError naming
the file, the line and the field; nothing is dropped.  :func:`write_rss_folder` writes floats with ``repr``,
so a write and a load give the same problem bit for bit.  Rules and examples: ``docs/formats_rss.md``; the
Utah/Patwari 44-node layout: :mod:`sensorcal_jax.io.rss_utah`.
"""

from __future__ import annotations

import csv
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .rss_check import (
    DEFAULT_MAX_RSS_DB,
    check_max_rss_db,
    default_area,
    unconnected_nodes,
    validate,
)

__all__ = [
    "RSSProblem",
    "from_arrays",
    "load_rss_folder",
    "write_rss_folder",
    "default_area",
    "DEFAULT_MAX_RSS_DB",
    "LINKS_HEADER",
    "NODES_HEADER",
    "TRUTH_HEADER",
    "AREA_HEADER",
]

LINKS_HEADER = ("from", "to", "rss_db")
NODES_HEADER = ("node", "x", "y", "anchor")
TRUTH_HEADER = ("node", "x", "y")
AREA_HEADER = ("xmin", "ymin", "xmax", "ymax")
_FLAGS = {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False}


@dataclass(frozen=True, eq=False)
class RSSProblem:
    """A validated RSS data set (build it with :meth:`from_arrays`; the arrays are read-only).

    ``tx[k]``, ``rx[k]``, ``rss_db[k]``: reading k, transmitter and receiver indices into ``names``;
    ``anchor_positions`` has NaN rows for non-anchors; ``truth`` NaN rows for nodes whose truth is not known
    (None when none is); ``unconnected``: names of the non-anchor nodes with no reading at all (empty unless
    ``allow_unconnected``)."""

    names: tuple
    tx: np.ndarray
    rx: np.ndarray
    rss_db: np.ndarray
    anchors: np.ndarray
    anchor_positions: np.ndarray
    truth: np.ndarray | None
    area: np.ndarray
    source: str = ""
    unconnected: tuple = ()

    @property
    def n_nodes(self) -> int:
        return len(self.names)

    @property
    def n_readings(self) -> int:
        return int(self.rss_db.shape[0])

    @property
    def n_anchors(self) -> int:
        return int(np.count_nonzero(self.anchors))

    @property
    def unknown(self) -> np.ndarray:
        """Indices (int64) of the non-anchor nodes, in index order."""
        return np.flatnonzero(~self.anchors).astype(np.int64)

    def index(self, name) -> int:
        """The index of node ``name``; ValueError naming it when there is no such node."""
        try:
            return self.names.index(name)
        except ValueError:
            shown = list(self.names[:10]) + (["..."] if len(self.names) > 10 else [])
            raise ValueError(f"{self.source or 'RSS data'}: no node named {name!r} (nodes: {shown})") from None

    @classmethod
    def from_arrays(
        cls,
        names,
        tx,
        rx,
        rss_db,
        anchors,
        anchor_positions,
        truth=None,
        area=None,
        source: str = "",
        allow_unconnected: bool = False,
        max_rss_db: float = DEFAULT_MAX_RSS_DB,
    ) -> RSSProblem:
        """The one validating constructor (every loader and the simulator go through it); ValueError naming the
        field, the reading or the node otherwise.  The rules: ``docs/formats_rss.md``."""
        fields = validate(
            names, tx, rx, rss_db, anchors, anchor_positions, truth, area, str(source), allow_unconnected, max_rss_db
        )
        return cls(**fields, source=str(source))


from_arrays = RSSProblem.from_arrays


# ---------------------------------------------------------------------------------------------- reading CSV


def _read_table(path: Path, header: tuple, numeric: tuple = ()) -> list[tuple[int, dict]]:
    """[(line_number, {column: stripped text})] of a CSV file whose header is ``header`` (any order)."""
    if not path.is_file():
        raise ValueError(f"{path}: file not found" if not path.exists() else f"{path}: not a file")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f)
            rows = [(reader.line_num, [c.strip() for c in r]) for r in reader]
    except (UnicodeDecodeError, csv.Error) as e:
        raise ValueError(f"{path}: not a readable CSV text file ({e})") from None
    rows = [(i, r) for i, r in rows if r and r != [""]]
    want = ",".join(header)
    if not rows:
        raise ValueError(f"{path}: empty file (expected the header {want})")
    line, head = rows[0]
    if len(set(head)) != len(head):
        dup = sorted({h for h in head if head.count(h) > 1})
        raise ValueError(f"{path}: line {line}: repeated column(s) {dup}; the header must be {want}")
    extra, missing = [h for h in head if h not in header], [h for h in header if h not in head]
    if extra or missing:
        why = "; ".join(
            filter(None, [extra and f"unknown column(s) {extra}", missing and f"missing column(s) {missing}"])
        )
        hint = " (semicolon-separated? the files are comma-separated)" if ";" in ",".join(head) else ""
        raise ValueError(f"{path}: line {line}: {why}; the header must be {want}{hint}")
    out = []
    for i, r in rows[1:]:
        if len(r) != len(head):
            hint = ""
            for c in (head.index(n) for n in numeric):
                if len(r) > len(head) and c + 1 < len(r) and re.fullmatch(r"[+-]?\d+", r[c]) and r[c + 1].isdigit():
                    hint = f" (field {head[c]!r}: a comma decimal like '{r[c]},{r[c + 1]}'? write {r[c]}.{r[c + 1]})"
                    break
            raise ValueError(f"{path}: line {i}: {len(r)} fields, the header has {len(head)} ({','.join(head)}){hint}")
        out.append((i, dict(zip(head, r))))
    return out


_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?|[+-]?(nan|inf|infinity)", re.IGNORECASE)


def parse_number(where: str, field: str, text: str, finite: bool = True) -> float:
    """A float from ``text`` (a plain decimal, no thousands separators; finite unless ``finite=False``);
    ``where`` is 'FILE: line N'."""
    if not text:
        raise ValueError(f"{where}: field {field!r}: empty (a number is required)")
    if re.fullmatch(r"[+-]?\d+,\d+", text):
        raise ValueError(
            f"{where}: field {field!r}: not a number: {text!r} (comma decimal? write {text.replace(',', '.')})"
        )
    if not _NUMBER.fullmatch(text):
        unit = re.fullmatch(r"([+-]?[\d.]+(e[+-]?\d+)?)\s*(dbm|db|m|mw)", text, re.IGNORECASE)
        hint = f" (write the number without its unit: {unit.group(1)})" if unit else ""
        raise ValueError(f"{where}: field {field!r}: not a number: {text!r}{hint}")
    v = float(text)
    if finite and not math.isfinite(v):
        raise ValueError(f"{where}: field {field!r}: not finite: {text!r}")
    return v


def _name(where: str, field: str, text: str) -> str:
    if not text:
        raise ValueError(f"{where}: field {field!r}: empty node name")
    return text


def _read_nodes(path: Path):
    rows = _read_table(path, NODES_HEADER, numeric=("x", "y"))
    if not rows:
        raise ValueError(f"{path}: no node rows after the header")
    names, anchors, pos, line_of, folded = [], [], [], {}, {}
    for i, r in rows:
        at = f"{path}: line {i}"
        name = _name(at, "node", r["node"])
        if name in line_of:
            raise ValueError(f"{at}: field 'node': {name!r} repeated (first on line {line_of[name]})")
        if name.casefold() in folded:
            other, j = folded[name.casefold()]
            raise ValueError(
                f"{at}: field 'node': {name!r} and {other!r} (line {j}) differ only in case: probably the same "
                "node; give each node one name"
            )
        line_of[name], folded[name.casefold()] = i, (name, i)
        flag = _FLAGS.get(r["anchor"].lower())
        if flag is None:
            raise ValueError(f"{at}: field 'anchor': {r['anchor']!r} is not one of 1/0, true/false, yes/no")
        given = [c for c in ("x", "y") if r[c]]
        if flag and len(given) < 2:
            miss = [c for c in ("x", "y") if not r[c]]
            raise ValueError(f"{at}: field {miss[0]!r}: anchor {name!r} has no coordinate (anchors need x and y)")
        if not flag and given:
            raise ValueError(
                f"{at}: field {given[0]!r}: node {name!r} is not an anchor but has a coordinate; leave x, y blank "
                "for non-anchors (true positions go in truth.csv)"
            )
        pos.append([parse_number(at, c, r[c]) for c in ("x", "y")] if flag else [np.nan, np.nan])
        names.append(name)
        anchors.append(flag)
    return tuple(names), np.array(anchors, bool), np.array(pos, float).reshape(-1, 2), line_of


def _read_links(path: Path, names: tuple, max_rss_db: float):
    rows = _read_table(path, LINKS_HEADER, numeric=("rss_db",))
    if not rows:
        raise ValueError(f"{path}: no readings after the header")
    index = {n: k for k, n in enumerate(names)}
    folded = {n.casefold(): n for n in names}
    tx, rx, rss = [], [], []
    for i, r in rows:
        at = f"{path}: line {i}"
        ends = []
        for field in ("from", "to"):
            name = _name(at, field, r[field])
            if name not in index:
                near = folded.get(name.casefold())
                hint = f" (did you mean {near!r}?)" if near else ""
                raise ValueError(f"{at}: field {field!r}: node {name!r} is not in nodes.csv{hint}")
            ends.append(index[name])
        if ends[0] == ends[1]:
            raise ValueError(f"{at}: field 'to': a self-link ({r['from']!r} to itself); a node does not read itself")
        v = parse_number(at, "rss_db", r["rss_db"])
        if v > max_rss_db:
            raise ValueError(
                f"{at}: field 'rss_db': {r['rss_db']} dB is above max_rss_db = {max_rss_db:g} dB, above any "
                "transmit power: probably a unit mix-up (linear mW, an RSSI index, or a distance)"
            )
        tx.append(ends[0])
        rx.append(ends[1])
        rss.append(v)
    return np.array(tx, np.int64), np.array(rx, np.int64), np.array(rss, float)


def _read_truth(path: Path, names: tuple, anchors, anchor_positions) -> np.ndarray:
    rows = _read_table(path, TRUTH_HEADER, numeric=("x", "y"))
    if not rows:
        raise ValueError(f"{path}: no rows after the header (remove the file when the truth is unknown)")
    index = {n: k for k, n in enumerate(names)}
    truth, line_of = np.full((len(names), 2), np.nan), {}
    for i, r in rows:
        at = f"{path}: line {i}"
        name = _name(at, "node", r["node"])
        if name not in index:
            raise ValueError(f"{at}: field 'node': {name!r} is not in nodes.csv")
        if name in line_of:
            raise ValueError(f"{at}: field 'node': {name!r} repeated (first on line {line_of[name]})")
        line_of[name] = i
        k = index[name]
        truth[k] = [parse_number(at, c, r[c]) for c in ("x", "y")]
        if anchors[k]:
            off = np.abs(truth[k] - anchor_positions[k])
            if np.any(off > 1e-6 * np.maximum(1.0, np.abs(anchor_positions[k]))):
                c = ("x", "y")[int(np.argmax(off))]
                raise ValueError(
                    f"{at}: field {c!r}: anchor {name!r} at ({r['x']}, {r['y']}) here but at "
                    f"({float(anchor_positions[k][0])!r}, {float(anchor_positions[k][1])!r}) in nodes.csv"
                )
    return truth


def _read_area(path: Path) -> np.ndarray:
    rows = _read_table(path, AREA_HEADER, numeric=AREA_HEADER)
    if len(rows) != 1:
        at = f"line {rows[1][0]}: " if rows else ""
        raise ValueError(f"{path}: {at}expected exactly one row after the header, got {len(rows)}")
    i, r = rows[0]
    v = [parse_number(f"{path}: line {i}", c, r[c]) for c in AREA_HEADER]
    for lo, hi in (("xmin", "xmax"), ("ymin", "ymax")):
        if v[AREA_HEADER.index(hi)] <= v[AREA_HEADER.index(lo)]:
            raise ValueError(f"{path}: line {i}: field {hi!r}: {r[hi]} is not above {lo} = {r[lo]}")
    return np.array([v[:2], v[2:]], float)


# ---------------------------------------------------------------------------------------------- the folder


def load_rss_folder(folder, *, allow_unconnected=False, max_rss_db=DEFAULT_MAX_RSS_DB, area=None) -> RSSProblem:
    """Read a folder in the format of the module docstring into a validated :class:`RSSProblem`.

    ``area`` ([[xmin, ymin], [xmax, ymax]]) sets the prior box; given together with an ``area.csv`` the two
    must agree.  ``allow_unconnected``: non-anchor nodes with no reading are kept (recorded in
    ``unconnected``; the model samples them from the prior box) instead of refused."""
    d = Path(os.fspath(folder))
    if not d.exists():
        raise ValueError(f"{d}: RSS data folder not found")
    if not d.is_dir():
        raise ValueError(f"{d}: not a folder (an RSS data set is a folder holding links.csv and nodes.csv)")
    max_rss_db = check_max_rss_db(max_rss_db)
    names, anchors, ap, line_of = _read_nodes(d / "nodes.csv")
    tx, rx, rss = _read_links(d / "links.csv", names, max_rss_db)
    truth = _read_truth(d / "truth.csv", names, anchors, ap) if (d / "truth.csv").exists() else None
    if (d / "area.csv").exists():
        in_file = _read_area(d / "area.csv")
        if area is not None and not np.array_equal(np.asarray(area, float), in_file):
            raise ValueError(
                f"{d / 'area.csv'}: the prior box {in_file.tolist()} differs from the area argument "
                f"{np.asarray(area).tolist()}; give it in one place"
            )
        area = in_file
    lonely = unconnected_nodes(len(names), tx, rx, anchors)
    if lonely.size and not allow_unconnected:
        first = names[lonely[0]]
        raise ValueError(
            f"{d / 'nodes.csv'}: line {line_of[first]}: field 'node': node(s) {[names[k] for k in lonely]} have "
            "no reading in links.csv; allow_unconnected: true samples them from the prior box"
        )
    return RSSProblem.from_arrays(
        names, tx, rx, rss, anchors, ap, truth, area, str(d), allow_unconnected=allow_unconnected, max_rss_db=max_rss_db
    )


def _write(path: Path, header, rows) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def write_rss_folder(problem: RSSProblem, folder) -> None:
    """Write ``problem`` as a folder (created if needed) that :func:`load_rss_folder` reads back as an equal
    problem.  Existing files of the format are overwritten; a ``truth.csv`` (the problem has no truth) or an
    ``area.csv`` (its area is the default one) already there is removed, so the folder reads back as this
    problem.  ``source`` is not stored; read the folder with ``allow_unconnected=True`` when
    ``problem.unconnected`` is not empty."""
    if not isinstance(problem, RSSProblem):
        raise ValueError(f"problem must be an RSSProblem, got {type(problem).__name__}")
    d = Path(os.fspath(folder))
    if d.exists() and not d.is_dir():
        raise ValueError(f"{d}: not a folder")
    d.mkdir(parents=True, exist_ok=True)
    r = lambda v: repr(float(v))
    names = problem.names
    rows = [
        [n, *((r(x), r(y)) if a else ("", "")), 1 if a else 0]
        for n, a, (x, y) in zip(names, problem.anchors, problem.anchor_positions)
    ]
    _write(d / "nodes.csv", NODES_HEADER, rows)
    readings = zip(problem.tx.tolist(), problem.rx.tolist(), problem.rss_db.tolist())
    _write(d / "links.csv", LINKS_HEADER, [[names[i], names[j], r(v)] for i, j, v in readings])
    if problem.truth is None:
        (d / "truth.csv").unlink(missing_ok=True)
    else:
        known = np.flatnonzero(np.isfinite(problem.truth[:, 0]))
        _write(d / "truth.csv", TRUTH_HEADER, [[names[k], *map(r, problem.truth[k])] for k in known])
    if np.array_equal(problem.area, default_area(problem.anchor_positions[problem.anchors])):
        (d / "area.csv").unlink(missing_ok=True)
    else:
        _write(d / "area.csv", AREA_HEADER, [[*map(r, problem.area.reshape(-1))]])
