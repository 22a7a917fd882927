"""Where detectors put their events.

A detector (camera, serial reader) knows nothing about networks: it calls
``sink.submit(sensor, t_detect)`` once per detection, where ``sensor`` is the
sensor's label (a non-empty string without whitespace, at most 64 characters)
and ``t_detect`` is the detection time in seconds since the Unix epoch on the
detector's own clock (``time.time()``).  ``submit`` returns the event's
sequence number, unique per sensor.

Three sinks live here (a list, the events CSV, and a tee to several); the network one is
:class:`sensorcal_jax.acquisition.client.EventClient` (durable outbox, reconnect and resend).  This module is
pure Python (no JAX).
"""

from __future__ import annotations

import csv
import math
import os
import re
import threading
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from .events_format import HEADER, HEADER_LINE, format_row

__all__ = ["EventSink", "ListSink", "CsvSink", "TeeSink", "SubmittedEvent", "validate_sensor_label", "validate_event"]

_LABEL = re.compile(r"^[A-Za-z0-9_.:\-]{1,64}$")


def validate_sensor_label(sensor: object) -> str:
    """Return ``sensor`` if it is a valid label, else raise ValueError naming it."""
    if not isinstance(sensor, str) or not _LABEL.match(sensor):
        raise ValueError(
            f"sensor label {sensor!r} is invalid: use 1-64 characters from A-Z a-z 0-9 _ . : - (no whitespace)"
        )
    return sensor


def validate_event(sensor: object, t_detect: object) -> float:
    """What every sink checks in ``submit``: a valid label and a finite time (returned as float)."""
    validate_sensor_label(sensor)
    t = float(t_detect)
    if not math.isfinite(t):
        raise ValueError(f"t_detect must be finite, got {t_detect!r}")
    return t


@runtime_checkable
class EventSink(Protocol):
    def submit(self, sensor: str, t_detect: float) -> int:  # pragma: no cover - protocol
        ...


@dataclass(frozen=True)
class SubmittedEvent:
    sensor: str
    seq: int
    t_detect: float


class ListSink:
    """In-memory sink: keeps every submitted event in ``.events`` (thread safe)."""

    def __init__(self) -> None:
        self.events: list[SubmittedEvent] = []
        self._next: dict[str, int] = {}
        self._lock = threading.Lock()

    def submit(self, sensor: str, t_detect: float) -> int:
        t = validate_event(sensor, t_detect)
        with self._lock:
            seq = self._next.get(sensor, 0)
            self._next[sensor] = seq + 1
            self.events.append(SubmittedEvent(sensor, seq, t))
        return seq

    def close(self) -> None:
        pass


class CsvSink:
    """Offline sink: appends rows of the events file
    (:mod:`~sensorcal_jax.acquisition.events_format`) to a file or stream.

    A new or empty file gets the header.  Every row is flushed, and fsync'ed when
    the sink owns a file (``fsync=True``, the default).  Sequence numbers continue
    from the rows already in the file for each sensor, so names derived from them
    (snapshots) stay unique across runs.  An existing file with another header is
    refused.
    """

    HEADER = HEADER

    def __init__(self, target, *, fsync: bool = True) -> None:
        self._lock = threading.Lock()
        self._next: dict[str, int] = {}
        self._own = not hasattr(target, "write")
        self.path = os.fspath(target) if self._own else getattr(target, "name", "<stream>")
        if self._own:
            if os.path.exists(self.path) and os.path.getsize(self.path) > 0:
                with open(self.path, newline="") as fh:
                    rows = list(csv.reader(fh))
                if not rows or tuple(rows[0]) != self.HEADER:
                    raise ValueError(f"{self.path} exists but is not a '{HEADER_LINE}' events CSV")
                for r in rows[1:]:
                    if len(r) >= 2:
                        self._next[r[1]] = self._next.get(r[1], 0) + 1
                self._fh = open(self.path, "a", newline="")
            else:
                d = os.path.dirname(os.path.abspath(self.path))
                os.makedirs(d, exist_ok=True)
                self._fh = open(self.path, "w", newline="")
                self._write_line(HEADER_LINE)
        else:
            self._fh = target
            try:
                empty = self._fh.tell() == 0
            except (OSError, ValueError):
                empty = True
            if empty:
                self._write_line(HEADER_LINE)
        self._fsync = fsync and self._own

    def _write_line(self, text: str) -> None:
        self._fh.write(text + "\n")
        self._fh.flush()
        if getattr(self, "_fsync", False):
            try:
                os.fsync(self._fh.fileno())
            except OSError:  # pragma: no cover - e.g. pipes
                pass

    def submit(self, sensor: str, t_detect: float) -> int:
        t = validate_event(sensor, t_detect)
        with self._lock:
            if self._fh.closed:
                raise RuntimeError(f"CsvSink({self.path}) is closed")
            seq = self._next.get(sensor, 0)
            self._next[sensor] = seq + 1
            self._write_line(format_row(t, sensor))
        return seq

    def close(self) -> None:
        with self._lock:
            if self._own and not self._fh.closed:
                self._fh.close()


class TeeSink:
    """Submits every event to each of ``sinks``; returns the first sink's sequence number."""

    def __init__(self, sinks: list) -> None:
        if not sinks:
            raise ValueError("TeeSink needs at least one sink")
        self.sinks = list(sinks)

    def submit(self, sensor: str, t_detect: float) -> int:
        seqs = [s.submit(sensor, t_detect) for s in self.sinks]
        return seqs[0]

    def submit_snapshot(self, sensor: str, seq: int, jpeg: bytes) -> None:
        """Hands the snapshot to the sinks that take snapshots (the network client)."""
        for s in self.sinks:
            if hasattr(s, "submit_snapshot"):
                s.submit_snapshot(sensor, seq, jpeg)

    def close(self) -> None:
        for s in self.sinks:
            close = getattr(s, "close", None)
            if close is not None:
                close()
