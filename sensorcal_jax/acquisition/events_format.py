"""The events file (standard library only): CSV, header ``time,sensor``, one detection a row.

``time`` is seconds (the server clock's epoch seconds in an export) written as
``repr(float(t))``, the shortest text that reads back as the same double, so a
file written here and read back gives the values exactly.  ``sensor`` is a
string label (quoted as CSV quotes it when it holds a comma, quote or newline).
Readers accept the two columns in any order, extra columns (named in the header),
blank lines and rows in any order; writers put ``time,sensor`` first.  A row with
more fields than the header is refused like a short one (with a hint when the
extra field is a decimal comma: ``12,3,cam-1``).

Written by :class:`~sensorcal_jax.acquisition.sink.CsvSink` (appending),
:func:`~sensorcal_jax.acquisition.store.export_csv` and
:func:`sensorcal_jax.io.events.save_events`; read by
:func:`sensorcal_jax.io.events.load_events` through :func:`read_events_file`.
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections.abc import Iterable

__all__ = [
    "HEADER",
    "HEADER_LINE",
    "format_time",
    "format_row",
    "header_columns",
    "read_events_file",
    "write_events_file",
]

HEADER = ("time", "sensor")
HEADER_LINE = ",".join(HEADER)
_QUOTE_IF = (",", '"', "\n", "\r")


def format_time(t: float) -> str:
    """``t`` as the file writes it; ValueError for a time that is not finite."""
    v = float(t)
    if not math.isfinite(v):
        raise ValueError(f"event time must be finite, got {t!r}")
    return repr(v)


def format_row(t: float, sensor: str) -> str:
    """One row (without its newline)."""
    s = str(sensor)
    if any(c in s for c in _QUOTE_IF):
        s = '"' + s.replace('"', '""') + '"'
    return f"{format_time(t)},{s}"


def write_events_file(path: str | os.PathLike, rows: Iterable[tuple[float, str]]) -> int:
    """Write the header and ``(time, sensor)`` rows to ``path`` atomically.

    The rows go to ``<path>.tmp``, which is fsync'ed and renamed over ``path``, so a
    reader never sees half a file.  Returns the number of rows.
    """
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        raise ValueError(f"cannot write {path!r}: directory {d!r} does not exist")
    if os.path.isdir(path):
        raise ValueError(f"cannot write {path!r}: it is a directory")
    tmp = path + ".tmp"
    n = 0
    try:
        with open(tmp, "w", newline="") as f:
            f.write(HEADER_LINE + "\n")
            for t, sensor in rows:
                f.write(format_row(t, sensor) + "\n")
                n += 1
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return n


def header_columns(header: list[str] | None, where: str) -> tuple[int, int]:
    """Indices of the ``time`` and ``sensor`` columns; ValueError naming what is missing."""
    if header is None:
        raise ValueError(f"{where} is empty (expected a header 'time,sensor')")
    cols = [h.strip().lower() for h in header]
    missing = [c for c in HEADER if c not in cols]
    if missing:
        hint = ""
        if len(header) == 1 and ";" in header[0]:
            hint = (
                " (the file is ';'-separated, as a spreadsheet with decimal commas writes it: save it "
                "comma-separated with '.' decimals)"
            )
        raise ValueError(f"{where}: missing column(s) {missing} in header {header!r}{hint}")
    return cols.index("time"), cols.index("sensor")


_INT = re.compile(r"[+-]?[0-9]+")
_DECIMAL_COMMA = re.compile(r"[+-]?[0-9]*,[0-9]+")


def _parse_row(row: list[str], it: int, isen: int, n_cols: int, where: str) -> tuple[float, str]:
    if len(row) <= max(it, isen):
        raise ValueError(f"{where}: expected {n_cols} fields, got {len(row)}")
    if len(row) > n_cols:
        hint = f" (extra field(s) {row[n_cols:]!r}; name each column in the header)"
        if it + 1 < len(row) and _INT.fullmatch(row[it].strip()) and row[it + 1].strip().isdigit():
            hint = f" (decimal comma? the time {row[it]},{row[it + 1]} must be written {row[it]}.{row[it + 1]})"
        raise ValueError(f"{where}: expected {n_cols} fields, got {len(row)}{hint}")
    try:
        tv = float(row[it])
    except ValueError:
        hint = ""
        if _DECIMAL_COMMA.fullmatch(row[it].strip()):
            hint = f" (decimal comma? write {row[it].strip().replace(',', '.')})"
        raise ValueError(f"{where}: time {row[it]!r} is not a number{hint}") from None
    if not math.isfinite(tv):
        raise ValueError(f"{where}: time {row[it]!r} is not finite")
    lab = row[isen].strip()
    if not lab:
        raise ValueError(f"{where}: empty sensor")
    return tv, lab


def read_events_file(path: str | os.PathLike) -> tuple[list[float], list[str]]:
    """Times and sensor labels of an events file, in file order.

    ValueError naming the file and the line for anything malformed: missing file,
    no header, missing column, a short row or one with more fields than the header,
    a time that is not a finite number, an empty sensor, text that is not CSV, or no
    rows at all.
    """
    path = os.fspath(path)
    where = f"events file {path!r}"
    if not os.path.exists(path):
        raise ValueError(f"{where} does not exist")
    times: list[float] = []
    sensors: list[str] = []
    with open(path, newline="", encoding="utf-8-sig") as f:  # (a BOM, as spreadsheets write, is skipped)
        try:
            reader = csv.reader(f)
            header = next(reader, None)
        except (UnicodeDecodeError, csv.Error) as e:
            raise ValueError(f"{where}: cannot read the header: {e}") from None
        it, isen = header_columns(header, where)
        try:
            for lineno, row in enumerate(reader, start=2):
                if not row or all(not x.strip() for x in row):
                    continue
                tv, lab = _parse_row(row, it, isen, len(header), f"{where} line {lineno}")
                times.append(tv)
                sensors.append(lab)
        except (UnicodeDecodeError, csv.Error) as e:
            raise ValueError(f"{where}: not a readable CSV text file: {e}") from None
    if not times:
        raise ValueError(f"{where} has a header but no events")
    return times, sensors
