"""Detection-event files as arrays: what the topology experiments read.

The file format (header ``time,sensor``, one row per detection, rows in any
order, extra columns ignored) lives in
:mod:`sensorcal_jax.acquisition.events_format`, shared with the CSV sink and
``python -m sensorcal_jax.acquisition.server export``; here the rows become
:class:`Events`, sorted by time (ties kept in file order).

What a file can hold that the model cannot (:func:`clean_events`, run by :func:`load_events`):

* **exact duplicates** -- the same (time, sensor) twice, as a file appended to itself or
  an export concatenated with an earlier one gives -- are *dropped* (the first kept),
  counted, and warned about.  Policy: a detector cannot fire twice at one instant, so
  the copy carries no information, and keeping it invents a zero-delay self-loop
  ``s -> s`` per duplicate (the model has no other way to explain it); refusing would
  make a user hand-edit a file whose only fault is being repeated.  The count goes into
  ``Events.hygiene`` (and the topology driver's summary).
* **near-duplicates** -- two detections of one sensor less than ``dead_time`` seconds
  apart (after the exact ones are gone) -- are counted and warned about, not dropped:
  whether they are one object seen twice or two objects is the user's call
  (``dead_time`` 0, the default, reports none).
* **stray sensors** -- labels with fewer than ``min_events`` detections (a typo, a test
  event) -- cannot support an edge: their events are *dropped*, each such sensor named
  in the warning and in ``Events.hygiene["sensors_dropped"]``.  The library default is
  1 (keep every sensor); the topology driver's ``data.min_events`` defaults to
  :data:`DEFAULT_MIN_EVENTS`.

What no detector network can produce is refused, with what is wrong (issue 29):

* **labels that differ only in case** (``CAM-1``, ``cam-1``): an error naming both, since
  they would become two sensors, each with half the detections of the one they most likely
  are; ``allow_case_variants=True`` keeps them apart when they are two sensors.  (An error,
  not a warning: a wrong merge or a wrong split both change the inferred graph, and only
  the user knows which one the file means.)
* **every time equal** with some sensor in more than one row (a clock that was not set, or
  the wrong column read as ``time``): a detector cannot fire twice at one instant, and the
  detections carry no delays and no order.  (One row per sensor at one instant is a batch
  the server stamped at once, and is read.)
* a row with more fields than the header, and a decimal comma (``12,3,cam-1``), are refused
  by the reader (:mod:`sensorcal_jax.acquisition.events_format`) naming the line.
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..acquisition.events_format import read_events_file, write_events_file

__all__ = [
    "Events",
    "load_events",
    "save_events",
    "events_from_arrays",
    "clean_events",
    "EventsWarning",
    "DEFAULT_MIN_EVENTS",
]

DEFAULT_MIN_EVENTS = 5  # the topology driver's data.min_events: fewer detections cannot support an edge


class EventsWarning(UserWarning):
    """Rows of an events file dropped or flagged by :func:`clean_events`."""


@dataclass(frozen=True)
class Events:
    """Time-sorted detections: ``times`` (n,), ``sensor`` (n,) indices into ``labels``."""

    times: np.ndarray
    sensor: np.ndarray
    labels: tuple[str, ...]
    hygiene: dict | None = field(default=None, compare=False, repr=False)  # what clean_events dropped/flagged

    def __len__(self) -> int:
        return int(self.times.shape[0])

    @property
    def n_sensors(self) -> int:
        return len(self.labels)

    def sensor_labels(self) -> list[str]:
        return [self.labels[i] for i in self.sensor]


def _natural_key(s: str):
    # ASCII digits only: str.isdigit() is also true of '¹', which int() refuses (a property test found it)
    return [int(t) if t.isascii() and t.isdigit() else t for t in re.split(r"([0-9]+)", s)]


def _no_case_variants(str_s, labels, where):
    """ValueError naming the first two labels that differ only in case (``CAM-1``, ``cam-1``)."""
    seen: dict[str, str] = {}
    for lab in labels:
        other = seen.setdefault(lab.casefold(), lab)
        if other != lab:
            n = {x: str_s.count(x) for x in (other, lab)}
            raise ValueError(
                f"{where}: sensor labels {other!r} ({n[other]} detection(s)) and {lab!r} ({n[lab]}) differ only "
                "in case: one sensor written two ways? write it one way, or pass allow_case_variants=True "
                "if they are two sensors"
            )


def events_from_arrays(
    times, sensors, labels=None, where: str = "events", *, allow_case_variants: bool = False
) -> Events:
    """Validate and sort.  ``sensors`` are labels (str) or integer indices into ``labels``.  Labels read from
    ``sensors`` that differ only in case are an error unless ``allow_case_variants`` (given ``labels`` are
    taken as they are)."""
    t = np.asarray(times, dtype=float).reshape(-1)
    s = list(sensors)
    if len(s) != t.shape[0]:
        raise ValueError(f"{where}: {t.shape[0]} times but {len(s)} sensors")
    if t.shape[0] == 0:
        raise ValueError(f"{where}: no events")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ValueError(f"{where}: time of event {int(bad[0])} is not finite ({t[bad[0]]})")
    if labels is None:
        str_s = [str(x) for x in s]
        labels = tuple(sorted(set(str_s), key=_natural_key))
        if not allow_case_variants:
            _no_case_variants(str_s, labels, where)
        index = {lab: i for i, lab in enumerate(labels)}
        idx = np.array([index[x] for x in str_s], dtype=np.int32)
    else:
        labels = tuple(str(x) for x in labels)
        if len(set(labels)) != len(labels):
            raise ValueError(f"{where}: sensor labels are not unique")
        if s and isinstance(s[0], str):
            index = {lab: i for i, lab in enumerate(labels)}
            unknown = sorted({x for x in s if x not in index})
            if unknown:
                raise ValueError(f"{where}: unknown sensor ids {unknown[:5]} (known: {list(labels)[:10]})")
            idx = np.array([index[x] for x in s], dtype=np.int32)
        else:
            idx = np.asarray(s, dtype=np.int64)
            if idx.size and (idx.min() < 0 or idx.max() >= len(labels)):
                raise ValueError(f"{where}: sensor index out of range 0..{len(labels) - 1}")
            idx = idx.astype(np.int32)
    order = np.argsort(t, kind="stable")
    return Events(t[order], idx[order], labels)


def _check_count(name, v, lo):
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    return int(v)


def clean_events(ev: Events, min_events: int = 1, dead_time: float = 0.0, where: str = "events") -> Events:
    """``ev`` without exact duplicate (time, sensor) rows and without the events of sensors seen fewer
    than ``min_events`` times; near-duplicates (same sensor, 0 < dt < ``dead_time``) counted.  Warns
    (:class:`EventsWarning`) for each kind found; the returned ``Events.hygiene`` holds the counts:
    ``n_rows``, ``exact_duplicates_dropped``, ``near_duplicates``, ``dead_time``, ``min_events``,
    ``sensors_dropped`` ({label: detections}), ``stray_events_dropped``, ``n_events``."""
    min_events = _check_count("min_events", min_events, 1)
    if (
        isinstance(dead_time, (bool, np.bool_))
        or not isinstance(dead_time, (int, float, np.floating, np.integer))
        or not (np.isfinite(dead_time) and dead_time >= 0)
    ):
        raise ValueError(f"dead_time must be a finite number >= 0 (seconds), got {dead_time!r}")
    t, s = np.asarray(ev.times, float), np.asarray(ev.sensor, np.int64)
    n_rows = len(t)
    order = np.lexsort((np.arange(n_rows), t, s))  # by sensor, then time, then file order
    ts, ss = t[order], s[order]
    same = ss[1:] == ss[:-1]
    dup = np.zeros(n_rows, bool)
    dup[order[1:]] = same & (ts[1:] == ts[:-1])
    gaps = np.diff(ts)[same]
    near = int(np.sum((gaps > 0) & (gaps < dead_time))) if dead_time > 0 else 0
    keep = ~dup
    counts = np.bincount(s[keep], minlength=ev.n_sensors)
    stray = [i for i in range(ev.n_sensors) if counts[i] < min_events]
    keep &= ~np.isin(s, stray)
    report = {
        "n_rows": int(n_rows),
        "exact_duplicates_dropped": int(dup.sum()),
        "near_duplicates": near,
        "dead_time": float(dead_time),
        "min_events": min_events,
        "sensors_dropped": {ev.labels[i]: int(counts[i]) for i in stray},
        "stray_events_dropped": int(np.sum(np.isin(s, stray) & ~dup)),
        "n_events": int(keep.sum()),
    }
    if report["exact_duplicates_dropped"]:
        first = int(np.flatnonzero(dup)[0])
        warnings.warn(
            f"{where}: dropped {report['exact_duplicates_dropped']} exact duplicate (time, sensor) "
            f"row(s) of {n_rows} (first: time {float(t[first])!r}, sensor {ev.labels[s[first]]!r}); a file "
            "appended to itself? kept one of each",
            EventsWarning,
            stacklevel=2,
        )
    if near:
        warnings.warn(
            f"{where}: {near} pair(s) of detections of one sensor less than dead_time = {dead_time:g} s "
            "apart (kept; one object seen twice?)",
            EventsWarning,
            stacklevel=2,
        )
    if stray:
        named = ", ".join(f"{ev.labels[i]!r} ({int(counts[i])})" for i in stray[:10])
        warnings.warn(
            f"{where}: left out {len(stray)} sensor(s) with fewer than min_events = {min_events} "
            f"detections, too few to support an edge: {named}{' ...' if len(stray) > 10 else ''}",
            EventsWarning,
            stacklevel=2,
        )
    kept_sensors = [i for i in range(ev.n_sensors) if i not in set(stray)]
    if not kept_sensors or not keep.any():
        dups = f", after dropping {report['exact_duplicates_dropped']} exact duplicate(s)" if dup.any() else ""
        raise ValueError(
            f"{where}: no sensor has min_events = {min_events} detections (the most of one sensor is "
            f"{int(counts.max())}, of {ev.n_sensors} distinct sensor(s) in {n_rows} rows{dups})"
        )
    remap = np.full(ev.n_sensors, -1, np.int64)
    remap[kept_sensors] = np.arange(len(kept_sensors))
    return Events(t[keep], remap[s[keep]].astype(np.int32), tuple(ev.labels[i] for i in kept_sensors), report)


def load_events(
    path: str | os.PathLike,
    min_sensors: int = 2,
    *,
    min_events: int = 1,
    dead_time: float = 0.0,
    allow_case_variants: bool = False,
) -> Events:
    """Read an events CSV; a clear error naming the row/field for anything malformed.

    Exact duplicate rows are dropped, near-duplicates within ``dead_time`` counted and sensors with fewer
    than ``min_events`` detections left out, each with a warning (:func:`clean_events`; the counts in
    ``.hygiene``).  Labels differing only in case (unless ``allow_case_variants``) and a file whose every
    time is equal while a sensor repeats are errors (module docstring)."""
    path = os.fspath(path)
    times, sensors = read_events_file(path)
    where = f"events file {path!r}"
    if len(times) > len(set(sensors)) and min(times) == max(times):
        raise ValueError(
            f"{where}: every time is equal ({times[0]!r} in all {len(times)} rows, {len(set(sensors))} sensors): a "
            "detector cannot fire twice at one instant, and the detections carry no delays and no order; a clock "
            "that was not set, or the wrong column named 'time'?"
        )
    ev = events_from_arrays(times, sensors, where=where, allow_case_variants=allow_case_variants)
    ev = clean_events(ev, min_events, dead_time, where)
    if ev.n_sensors < min_sensors:
        left = ev.hygiene["sensors_dropped"]
        why = f" after leaving out {sorted(left)} (fewer than min_events = {min_events} detections)" if left else ""
        raise ValueError(
            f"events file {path!r}: only {ev.n_sensors} distinct sensor(s) ({list(ev.labels)}){why}; "
            f"topology inference needs at least {min_sensors}"
        )
    return ev


def save_events(path: str | os.PathLike, events: Events) -> None:
    """Write ``events`` as an events file (atomically; times read back exactly)."""
    write_events_file(path, ((t, events.labels[s]) for t, s in zip(events.times, events.sensor)))
