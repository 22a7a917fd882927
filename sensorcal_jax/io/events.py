"""Detection-event files as arrays: what the topology experiments read.

The file format (header ``time,sensor``, one row per detection, rows in any
order, extra columns ignored) lives in
:mod:`sensorcal_jax.acquisition.events_format`, shared with the CSV sink and
``python -m sensorcal_jax.acquisition.server export``; here the rows become
:class:`Events`, sorted by time (ties kept in file order).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..acquisition.events_format import read_events_file, write_events_file

__all__ = ["Events", "load_events", "save_events", "events_from_arrays"]


@dataclass(frozen=True)
class Events:
    """Time-sorted detections: ``times`` (n,), ``sensor`` (n,) indices into ``labels``."""

    times: np.ndarray
    sensor: np.ndarray
    labels: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.times.shape[0])

    @property
    def n_sensors(self) -> int:
        return len(self.labels)

    def sensor_labels(self) -> list[str]:
        return [self.labels[i] for i in self.sensor]


def _natural_key(s: str):
    import re

    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


def events_from_arrays(times, sensors, labels=None, where: str = "events") -> Events:
    """Validate and sort.  ``sensors`` are labels (str) or integer indices into ``labels``."""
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


def load_events(path: str | os.PathLike, min_sensors: int = 2) -> Events:
    """Read an events CSV; a clear error naming the row/field for anything malformed."""
    path = os.fspath(path)
    times, sensors = read_events_file(path)
    ev = events_from_arrays(times, sensors, where=f"events file {path!r}")
    if ev.n_sensors < min_sensors:
        raise ValueError(f"events file {path!r}: only {ev.n_sensors} distinct sensor(s) ({list(ev.labels)}); "
                         f"topology inference needs at least {min_sensors}")
    return ev


def save_events(path: str | os.PathLike, events: Events) -> None:
    """Write ``events`` as an events file (atomically; times read back exactly)."""
    write_events_file(path, ((t, events.labels[s]) for t, s in zip(events.times, events.sensor)))
