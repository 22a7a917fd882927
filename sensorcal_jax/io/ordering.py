"""Detections in arrival order, for the Ch.4 ordering-only topology: two CSV forms.

* the Ch.3 events file (header with ``time`` and ``sensor``; ``io.events.load_events``):
  the times only order the rows (ties keep file order);
* a file with a ``sensor`` column and no ``time``: the rows are already in arrival order.

Other columns named in the header are ignored (as in the Ch.3 format).  Errors name the file, the line
and the field: a missing or empty file, a header without a ``sensor`` column (the columns it has are
listed), a row with more fields than the header, an empty sensor, a non-numeric time or every time equal
(from ``io.events``), labels that differ only in case (``allow_case_variants=True`` keeps them apart), fewer
than two distinct sensors.

An empty row *between two detections* of a sensor-only file is an error naming its line, not skipped: the
rows are the arrival order, so the empty row is a detection whose sensor was lost (or a line broken in two),
and skipping it would join its neighbours into a transition nobody saw (issue 29: one skipped row moved the
searched number of agents from 6 to 8); a count in the summary would not say which transition is false, the
line number does.  Empty rows before the first or after the last detection join nothing and are ignored, as
are empty rows of a file with times (the times order its rows).
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass

import numpy as np

from .events import events_from_arrays, load_events

__all__ = ["OrderData", "load_order", "save_order"]


@dataclass(frozen=True)
class OrderData:
    """``sensor`` (n,) indices into ``labels`` in arrival order; ``has_times``: the file had a time column."""

    sensor: np.ndarray
    labels: tuple[str, ...]
    has_times: bool
    path: str | None = None

    def __len__(self) -> int:
        return int(self.sensor.shape[0])

    @property
    def n_sensors(self) -> int:
        return len(self.labels)


def _header(path):
    where = f"data file {path!r}"
    if not os.path.exists(path):
        raise ValueError(f"{where} does not exist")
    with open(path, newline="", encoding="utf-8-sig") as f:  # (a BOM is skipped, as io.events)
        try:
            header = next(csv.reader(f), None)
        except (UnicodeDecodeError, csv.Error) as e:
            raise ValueError(f"{where} line 1: cannot read the header: {e}") from None
    if header is None:
        raise ValueError(f"{where} is empty (expected a header with a 'sensor' column, and optionally 'time')")
    return [h.strip().lower() for h in header], header


def _read_sensor_only(path, isen, n_cols):
    where = f"data file {path!r}"
    labels, empty, last = [], None, None  # empty: the first empty row's line since the last detection's, last
    with open(path, newline="", encoding="utf-8-sig") as f:  # (a BOM is skipped, as io.events)
        try:
            reader = csv.reader(f)
            next(reader)
            for lineno, row in enumerate(reader, start=2):
                if not row or all(not x.strip() for x in row):
                    empty = empty or lineno
                    continue
                if len(row) <= isen:
                    raise ValueError(
                        f"{where} line {lineno}: expected {n_cols} fields, got {len(row)} (no 'sensor' field)"
                    )
                if len(row) > n_cols:
                    raise ValueError(
                        f"{where} line {lineno}: expected {n_cols} fields, got {len(row)} (extra field(s) "
                        f"{row[n_cols:]!r}; name each column in the header)"
                    )
                lab = row[isen].strip()
                if not lab:
                    raise ValueError(f"{where} line {lineno}: field 'sensor' is empty")
                if empty and labels:
                    raise ValueError(
                        f"{where} line {empty}: an empty row between the detections of lines {last} and {lineno}; "
                        "without times the rows are the arrival order, so it is a detection whose sensor was lost "
                        "or a broken line, and skipping it would invent a transition: remove the row or write its "
                        "sensor"
                    )
                labels.append(lab)
                empty, last = None, lineno
        except (UnicodeDecodeError, csv.Error) as e:
            raise ValueError(f"{where}: not a readable CSV text file: {e}") from None
    if not labels:
        raise ValueError(f"{where} has a header but no detections")
    return labels


def load_order(path: str | os.PathLike, min_sensors: int = 2, *, allow_case_variants: bool = False) -> OrderData:
    """The detections of ``path`` in arrival order (module docstring for the two forms and the errors)."""
    path = os.fspath(path)
    cols, raw = _header(path)
    where = f"data file {path!r}"
    if "sensor" not in cols:
        raise ValueError(
            f"{where} line 1: no 'sensor' column; unknown column(s) {raw!r} (expected 'sensor', optionally 'time')"
        )
    if "time" in cols:
        ev = load_events(path, min_sensors=1, allow_case_variants=allow_case_variants)
        sensor, labels, has_times = np.asarray(ev.sensor, np.int64), ev.labels, True
    else:
        labs = _read_sensor_only(path, cols.index("sensor"), len(cols))
        ev = events_from_arrays(
            np.arange(len(labs), dtype=float), labs, where=where, allow_case_variants=allow_case_variants
        )
        sensor, labels, has_times = np.asarray(ev.sensor, np.int64), ev.labels, False
    if len(labels) < min_sensors:
        raise ValueError(
            f"{where}: only {len(labels)} distinct sensor(s) ({list(labels)}); topology inference "
            f"needs at least {min_sensors}"
        )
    return OrderData(sensor, tuple(labels), has_times, path)


def save_order(path: str | os.PathLike, sensors, labels=None) -> None:
    """Write a sensor-only file (header ``sensor``, one detection a row in arrival order)."""
    s = list(sensors)
    if labels is not None:
        s = [labels[int(i)] for i in s]
    tmp = os.fspath(path) + ".tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["sensor"])
        for lab in s:
            w.writerow([str(lab)])
    os.replace(tmp, path)
