"""The reader: a serial port, a decoder, the duplicate filter and a sink.

Port handling
-------------
:class:`SerialReader` opens ports with ``serial.serial_for_url`` (``loop://``,
``/dev/ttyUSB0``, ``/dev/pts/N``, ``rfc2217://`` ...).  A read error (USB adaptor
unplugged, pty master closed) closes the port, resets the decoder (a partial
frame is counted in ``partial_discarded``) and reopens with exponential backoff
(0.5 s doubling to ``reopen_max``, every attempt logged); events already decoded
are already in the sink.  The read timeout (0.2 s) bounds how long a stop
request waits.  A port that has never opened (no device at that name) is tried
``open_retries`` more times (default 3: about 3.5 s), then ``run`` raises
:class:`PortUnavailable`; ``open_retries=None`` waits for the device however long
it takes.  Once the port has opened, a vanished one is reopened without a bound.

Note: this package is ``sensorcal_jax.acquisition.serial``; ``import serial``
below is an absolute import and gets pyserial.  Run the program with
``python -m``, not as a script path (which would put this directory first on
``sys.path``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable

import serial  # pyserial (absolute import, not this package)

if not hasattr(serial, "serial_for_url"):  # pragma: no cover - environment guard
    raise ImportError(
        "sensorcal_jax.acquisition.serial needs pyserial (pip install pyserial>=3.5); "
        f"'import serial' found {getattr(serial, '__file__', serial)!r} instead"
    )

from ..sink import EventSink, validate_sensor_label
from .decoders import (
    DEFAULT_MAX_FRAME,
    DEFAULT_MAX_LINE,
    DuplicateFilter,
    MoteEvent,
    ReaderStats,
    TextLineDecoder,
    TinyOSDecoder,
)
from .framing import DEFAULT_AM_TYPE, DEFAULT_BAUDRATE

__all__ = ["SerialReader", "PortUnavailable"]

log = logging.getLogger("sensorcal_jax.acquisition.serial")


class PortUnavailable(OSError):
    """A serial port that did not open within the reader's ``open_retries``."""


class SerialReader:
    """Reads a base station on a serial port and submits its detections to ``sink``.

    ``port`` is anything ``serial.serial_for_url`` takes.  ``run()`` loops until
    ``stop_event`` is set, ``max_events`` events were submitted during the call,
    or ``duration`` seconds passed; port failures never end it.  ``process()``
    decodes and submits bytes obtained elsewhere.
    """

    def __init__(
        self,
        port: str,
        baudrate: int = DEFAULT_BAUDRATE,
        protocol: str = "tinyos",
        sink: EventSink | None = None,
        *,
        prefix: str = "mote-",
        am_type: int = DEFAULT_AM_TYPE,
        allowed_nodes: Iterable[int] | None = None,
        read_timeout: float = 0.2,
        reopen_initial: float = 0.5,
        reopen_max: float = 30.0,
        dedup_window: int = 64,
        dedup_max_age: float = 60.0,
        max_frame: int = DEFAULT_MAX_FRAME,
        max_line: int = DEFAULT_MAX_LINE,
        stats_interval: float | None = None,
        clock: Callable[[], float] = time.time,
        serial_kwargs: dict | None = None,
        open_retries: int | None = 3,
    ) -> None:
        if not isinstance(port, str) or not port:
            raise ValueError(f"port must be a non-empty string (device path or URL), got {port!r}")
        if isinstance(baudrate, bool) or not isinstance(baudrate, int) or baudrate <= 0:
            raise ValueError(f"baudrate must be a positive integer, got {baudrate!r}")
        if protocol not in ("tinyos", "text"):
            raise ValueError(f"protocol must be 'tinyos' or 'text', got {protocol!r}")
        if sink is None or not callable(getattr(sink, "submit", None)):
            raise ValueError("sink must be an object with submit(sensor, t_detect)")
        if not isinstance(prefix, str) or len(prefix) > 54:
            raise ValueError(f"prefix must be a string of at most 54 characters, got {prefix!r}")
        validate_sensor_label(prefix + "0")  # raises ValueError naming a bad prefix
        if not 0 < read_timeout <= 5:
            raise ValueError(f"read_timeout must be in (0, 5] seconds, got {read_timeout!r}")
        if not reopen_initial > 0:
            raise ValueError(f"reopen_initial must be > 0 seconds, got {reopen_initial!r}")
        if not reopen_max >= reopen_initial:
            raise ValueError(f"reopen_max must be >= reopen_initial, got {reopen_max!r}")
        if open_retries is not None and (
            isinstance(open_retries, bool) or not isinstance(open_retries, int) or open_retries < 0
        ):
            raise ValueError(f"open_retries must be a non-negative integer or None, got {open_retries!r}")
        if stats_interval is not None and not stats_interval > 0:
            raise ValueError(f"stats_interval must be > 0 seconds or None, got {stats_interval!r}")
        self.url = port
        self.baudrate = baudrate
        self.protocol = protocol
        self.sink = sink
        self.prefix = prefix
        self.read_timeout = float(read_timeout)
        self.reopen_initial = float(reopen_initial)
        self.reopen_max = float(reopen_max)
        self.stats_interval = stats_interval
        self.open_retries = open_retries
        self._open_error: BaseException | None = None
        self.allowed_nodes: frozenset[int] | None = None
        if allowed_nodes is not None:
            nodes = frozenset(allowed_nodes)
            for n in nodes:
                if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                    raise ValueError(f"allowed_nodes must hold non-negative integers, got {n!r}")
            self.allowed_nodes = nodes
        self.stats = ReaderStats()
        if protocol == "tinyos":
            self.decoder: TinyOSDecoder | TextLineDecoder = TinyOSDecoder(
                am_type, max_frame=max_frame, stats=self.stats
            )
        else:
            self.decoder = TextLineDecoder(max_line=max_line, stats=self.stats)
        self.dedup = DuplicateFilter(dedup_window, dedup_max_age, stats=self.stats)
        self._clock = clock
        self._serial_kwargs = dict(serial_kwargs or {})
        self._port = None
        self._opened_at = 0.0
        self._delay = self.reopen_initial
        self._next_open = 0.0  # monotonic time of the next open attempt
        self._unknown_warned: dict[int, float] = {}

    # -- port handling
    @property
    def port(self):
        """The open pyserial port object, or None."""
        return self._port

    @property
    def is_open(self) -> bool:
        return self._port is not None

    def open(self) -> bool:
        """Try once to open the port; True on success (failures are counted and logged).

        A ``ValueError`` from pyserial (unknown URL scheme, impossible settings)
        is a configuration error, not a vanished port: it propagates.
        """
        if self._port is not None:
            return True
        try:
            p = serial.serial_for_url(
                self.url, baudrate=self.baudrate, timeout=self.read_timeout, **self._serial_kwargs
            )
        except (serial.SerialException, OSError) as exc:
            self.stats.reopen_attempts += 1
            self._open_error = exc
            log.warning("cannot open serial port %s: %s", self.url, exc)
            return False
        self._port = p
        self._opened_at = time.monotonic()
        self.stats.opens += 1
        log.info("opened serial port %s at %d baud (%s protocol)", self.url, self.baudrate, self.protocol)
        return True

    def close(self) -> None:
        p, self._port = self._port, None
        if p is not None:
            try:
                p.close()
            except Exception as exc:  # a vanished device may fail to close
                log.debug("closing %s: %s", self.url, exc)

    def __enter__(self) -> SerialReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _port_failed(self, exc: BaseException) -> None:
        self.stats.read_errors += 1
        log.warning("serial port %s failed (%s: %s); closing it, will reopen", self.url, type(exc).__name__, exc)
        self.close()
        self.decoder.reset()
        self._schedule_reopen()

    def _schedule_reopen(self) -> None:
        self._next_open = time.monotonic() + self._delay
        log.warning("retrying serial port %s in %.2f s", self.url, self._delay)
        self._delay = min(self._delay * 2, self.reopen_max)

    def _give_up_unopened(self, t0: float) -> None:
        """Raise :class:`PortUnavailable` once a port that never opened has failed ``1 + open_retries`` times."""
        n = self.stats.reopen_attempts
        if self.stats.opens == 0 and self.open_retries is not None and n > self.open_retries:
            attempts = f"{n} attempt{'s' if n != 1 else ''} over {time.monotonic() - t0:.1f} s"
            raise PortUnavailable(
                f"serial port {self.url} did not open in {attempts} (no device there?): {self._open_error}"
            )

    def _read_chunk(self) -> bytes:
        p = self._port
        data = p.read(1)
        if data:
            n = p.in_waiting
            if n:
                data += p.read(n)
        return bytes(data)

    # -- decoding and submitting
    def process(self, data: bytes, t_detect: float | None = None) -> list[MoteEvent]:
        """Decode ``data``, filter, de-duplicate, submit; return the submitted events."""
        t = self._clock() if t_detect is None else float(t_detect)
        try:
            events = self.decoder.feed(data)
        except Exception:  # pragma: no cover - the decoders are fuzz-tested not to raise
            self.stats.internal_errors += 1
            log.exception("decoder error; resetting the decoder")
            self.decoder.reset()
            return []
        out: list[MoteEvent] = []
        for ev in events:
            if self.allowed_nodes is not None and ev.node_id not in self.allowed_nodes:
                self.stats.unknown_node += 1
                self._warn_unknown(ev.node_id)
                continue
            if not self.dedup.accept(ev):
                continue
            label = f"{self.prefix}{ev.node_id}"
            try:
                self.sink.submit(label, t)
            except Exception:
                self.stats.sink_errors += 1
                log.exception("sink rejected event %s at %.6f (%r); event lost", label, t, ev)
                continue
            self.stats.submitted += 1
            out.append(ev)
        return out

    def _warn_unknown(self, node_id: int) -> None:
        now = time.monotonic()
        last = self._unknown_warned.get(node_id)
        if last is None or now - last >= 60.0:  # at most once a minute per id
            if len(self._unknown_warned) > 4096:
                self._unknown_warned.clear()
            self._unknown_warned[node_id] = now
            log.warning("event from unknown node id %d dropped (not in allowed_nodes)", node_id)

    # -- main loop
    def run(
        self,
        stop_event: threading.Event | None = None,
        max_events: int | None = None,
        duration: float | None = None,
    ) -> ReaderStats:
        """Read until stopped; returns the (live) stats object.

        Events are never dropped to meet ``max_events``: all events of the last
        chunk are submitted, so slightly more may be submitted.  The port stays
        open on return (call :meth:`close`).
        """
        if max_events is not None and (
            isinstance(max_events, bool) or not isinstance(max_events, int) or max_events < 0
        ):
            raise ValueError(f"max_events must be a non-negative integer or None, got {max_events!r}")
        if duration is not None and not duration >= 0:
            raise ValueError(f"duration must be >= 0 seconds or None, got {duration!r}")
        stop = stop_event if stop_event is not None else threading.Event()
        t0 = time.monotonic()
        t_end = None if duration is None else t0 + duration
        base = self.stats.submitted
        next_stats = None if self.stats_interval is None else t0 + self.stats_interval
        while not stop.is_set():
            now = time.monotonic()
            if t_end is not None and now >= t_end:
                break
            if max_events is not None and self.stats.submitted - base >= max_events:
                break
            if next_stats is not None and now >= next_stats:
                log.info("serial stats: %s", self.stats.summary())
                next_stats = now + self.stats_interval
            if self._port is None:
                if now < self._next_open:
                    wait = min(self._next_open - now, 1.0)
                    if t_end is not None:
                        wait = min(wait, max(t_end - now, 0.0))
                    stop.wait(wait)
                    continue
                if not self.open():
                    self._give_up_unopened(t0)
                    self._schedule_reopen()
                    continue
            try:
                data = self._read_chunk()
            except Exception as exc:  # SerialException, OSError, or pyserial internals
                self._port_failed(exc)
                continue
            if data:
                self.process(data, self._clock())
                self._delay = self.reopen_initial
            elif time.monotonic() - self._opened_at >= 60.0:
                self._delay = self.reopen_initial  # a port that stays up earns a fresh backoff
        return self.stats
