"""Incremental decoders of the base station's byte stream, and the duplicate filter.

Decoder rules (each non-empty frame lands in exactly one counter):
``bad_escape`` (0x7D directly before 0x7E, or 0x7D 0x7D), ``too_long`` (more than
``max_frame`` unescaped bytes, default 256), ``malformed`` (fewer than 3 bytes,
header cut short, ``length`` not equal to the bytes present, or a detection
payload under 8 bytes), ``bad_crc``, ``other_proto`` (valid CRC but unknown
protocol byte or non-AM dispatch id, e.g. TinyOS 1.x framing), ``acks``
(0x43 frames), ``other_am``, and ``frames_ok`` (decoded detections).  Bytes
before the first 0x7E after start or reset are ``garbage_bytes``.  Any 0x7E
resynchronises, so a good frame after garbage is decoded.  Assumptions: like the
TinyOS receivers we accept ``0x7D x`` for any other ``x`` (the CRC catches
corruption); the reader only listens and never sends acks (motes send
NOACK packets, which need none); TinyOS 1.x framing is not supported.

Wire protocol 2: text lines (``--protocol text``)
------------------------------------------------
Arduino/ESP32-style ``node_id[,seq]\\n`` in ASCII decimal (``\\r\\n`` accepted,
spaces or tabs around fields allowed, blank lines ignored).  Lines longer than
``max_line`` (128) bytes, non-numeric fields, numbers of 2**32 or more and
invalid UTF-8 are counted in ``malformed`` and dropped.  Without a ``seq`` there
is nothing to de-duplicate on.

Duplicates and reboots
----------------------
Radios retransmit, so an event whose key ``(node_id, seq, counter)`` (text:
``(node_id, seq)``) was seen among that node's last ``dedup_window`` (64) keys
and less than ``dedup_max_age`` (60 s) ago is dropped and counted in
``duplicates``.  A mote reboot restarts ``seq`` at 0: for TinyOS frames the
``counter`` differs, so the new events pass; in addition a ``seq`` of 0 after a
non-zero ``seq`` clears that node's window (``seq_resets``; a 2**16 wrap looks
the same and is harmless).  So a reboot never blocks a mote for longer than the
window/age, and usually not at all.

"""

from __future__ import annotations

import logging
import re
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, fields

from .framing import (
    _HEADER,
    _PAYLOAD,
    DEFAULT_AM_TYPE,
    HDLC_ESCAPE,
    PAYLOAD_LEN,
    SERIAL_PROTO_ACK,
    SERIAL_PROTO_PACKET_ACK,
    SERIAL_PROTO_PACKET_NOACK,
    TOS_SERIAL_ACTIVE_MESSAGE_ID,
    _check_uint,
    crc16,
)

__all__ = [
    "MoteEvent",
    "ReaderStats",
    "TinyOSDecoder",
    "TextLineDecoder",
    "DuplicateFilter",
    "DEFAULT_MAX_FRAME",
    "DEFAULT_MAX_LINE",
]

log = logging.getLogger("sensorcal_jax.acquisition.serial")

DEFAULT_MAX_FRAME = 256
DEFAULT_MAX_LINE = 128
_MAX_TEXT_NUMBER = 2**32 - 1

# ---------------------------------------------------------------------------
# Events and statistics


@dataclass(frozen=True)
class MoteEvent:
    """One decoded detection.

    ``seq`` is None for text lines without a sequence; ``counter``, ``am_type``
    and ``src`` (the AM source address of the serial header) are None for text.
    """

    node_id: int
    seq: int | None = None
    counter: int | None = None
    am_type: int | None = None
    src: int | None = None


@dataclass
class ReaderStats:
    """Counters kept by the decoders and the reader (all start at 0)."""

    bytes_in: int = 0  # bytes fed to the decoder
    frames_ok: int = 0  # frames/lines decoded into a MoteEvent
    bad_crc: int = 0
    bad_escape: int = 0
    too_long: int = 0  # TinyOS frames over max_frame (text: over-long lines are malformed)
    malformed: int = 0
    other_am: int = 0  # valid frames of another AM type (skipped)
    other_proto: int = 0  # valid CRC, unknown protocol byte or dispatch id
    acks: int = 0  # SERIAL_PROTO_ACK frames (no payload)
    garbage_bytes: int = 0  # bytes before the first delimiter after start/reset
    partial_discarded: int = 0  # partial frame/line dropped by a reset (port lost)
    duplicates: int = 0
    seq_resets: int = 0  # seq went back to 0 (reboot or wrap): node's dedup window cleared
    unknown_node: int = 0  # node id not in allowed_nodes
    submitted: int = 0  # events handed to the sink
    sink_errors: int = 0  # sink.submit raised (event logged, lost)
    internal_errors: int = 0  # decoder bug caught (decoder reset); should stay 0
    opens: int = 0  # successful port opens
    reopen_attempts: int = 0  # failed open attempts
    read_errors: int = 0  # port failures while open (vanished port)

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def summary(self) -> str:
        return " ".join(f"{k}={v}" for k, v in self.as_dict().items())


# ---------------------------------------------------------------------------
# Decoders


class _DelimitedDecoder:
    """Incremental decoding of a byte stream cut by one delimiter byte: ``feed`` hands
    the bytes between delimiters to ``_absorb`` and calls ``_delimiter`` at each one."""

    _DELIM = b""

    def feed(self, data: bytes | bytearray | memoryview) -> list[MoteEvent]:
        data = bytes(data)
        self.stats.bytes_in += len(data)
        events: list[MoteEvent] = []
        pos, n = 0, len(data)
        while pos < n:
            i = data.find(self._DELIM, pos)
            if i < 0:
                self._absorb(data, pos, n)
                break
            self._absorb(data, pos, i)
            self._delimiter(events)
            pos = i + 1
        return events


class TinyOSDecoder(_DelimitedDecoder):
    """Incremental decoder of TinyOS 2.x serial frames.

    ``feed(chunk)`` accepts arbitrary byte chunks and returns the detections
    completed by them.  It never raises on any input, keeps at most
    ``2 * max_frame`` bytes buffered, and counts every rejected frame in
    ``stats`` (a :class:`ReaderStats`, shared with the reader if given).
    """

    _NOSYNC, _FRAME, _DISCARD = 0, 1, 2

    _DELIM = b"\x7e"

    def __init__(
        self,
        am_type: int = DEFAULT_AM_TYPE,
        *,
        max_frame: int = DEFAULT_MAX_FRAME,
        stats: ReaderStats | None = None,
    ) -> None:
        self.am_type = _check_uint("am_type", am_type, 8)
        if isinstance(max_frame, bool) or not isinstance(max_frame, int) or max_frame < 13:
            raise ValueError(f"max_frame must be an integer >= 13, got {max_frame!r}")
        self.max_frame = max_frame
        self.stats = stats if stats is not None else ReaderStats()
        self._raw = bytearray()  # escaped bytes of the current frame
        self._state = self._NOSYNC

    def reset(self) -> bool:
        """Forget any partial frame (counted) and wait for the next 0x7E."""
        partial = self._state == self._DISCARD or (self._state == self._FRAME and bool(self._raw))
        if partial:
            self.stats.partial_discarded += 1
        self._raw.clear()
        self._state = self._NOSYNC
        return partial

    # -- internals
    def _absorb(self, data: bytes, start: int, stop: int) -> None:
        if start >= stop:
            return
        if self._state == self._NOSYNC:
            self.stats.garbage_bytes += stop - start
        elif self._state == self._FRAME:
            self._raw += data[start:stop]
            if len(self._raw) > 2 * self.max_frame:  # unescaped length surely > max_frame
                self.stats.too_long += 1
                log.debug("frame over %d bytes dropped", self.max_frame)
                self._raw.clear()
                self._state = self._DISCARD
        # _DISCARD: drop until the next delimiter

    def _delimiter(self, events: list[MoteEvent]) -> None:
        if self._state == self._FRAME and self._raw:
            raw = bytes(self._raw)
            self._raw.clear()
            ev = self._frame(raw)
            if ev is not None:
                events.append(ev)
        self._state = self._FRAME

    def _frame(self, raw: bytes) -> MoteEvent | None:
        st = self.stats
        if HDLC_ESCAPE in raw:
            parts = raw.split(b"\x7d")
            body = bytearray(parts[0])
            for p in parts[1:]:
                if not p:  # 0x7D 0x7D, or 0x7D right before the delimiter
                    st.bad_escape += 1
                    log.debug("bad escape in frame %s", raw[:32].hex())
                    return None
                body.append(p[0] ^ 0x20)
                body += p[1:]
        else:
            body = raw
        if len(body) > self.max_frame:
            st.too_long += 1
            return None
        if len(body) < 3:
            st.malformed += 1
            return None
        content = bytes(body[:-2])
        if crc16(content) != (body[-2] | (body[-1] << 8)):
            st.bad_crc += 1
            log.debug("bad CRC in frame %s", bytes(body[:32]).hex())
            return None
        proto = content[0]
        if proto == SERIAL_PROTO_ACK:
            st.acks += 1
            return None
        if proto == SERIAL_PROTO_PACKET_NOACK:
            off = 1
        elif proto == SERIAL_PROTO_PACKET_ACK:
            off = 2
        else:
            st.other_proto += 1
            return None
        if len(content) < off + 1 + _HEADER.size:
            st.malformed += 1
            return None
        if content[off] != TOS_SERIAL_ACTIVE_MESSAGE_ID:
            st.other_proto += 1
            return None
        _dest, src, length, _group, am_type = _HEADER.unpack_from(content, off + 1)
        payload = content[off + 1 + _HEADER.size :]
        if length != len(payload):
            st.malformed += 1
            return None
        if am_type != self.am_type:
            st.other_am += 1
            return None
        if len(payload) < PAYLOAD_LEN:
            st.malformed += 1
            return None
        node_id, seq, counter = _PAYLOAD.unpack_from(payload, 0)
        st.frames_ok += 1
        return MoteEvent(node_id=node_id, seq=seq, counter=counter, am_type=am_type, src=src)


_TEXT_RE = re.compile(r"[ \t]*([0-9]{1,10})[ \t]*(?:,[ \t]*([0-9]{1,10})[ \t]*)?")


class TextLineDecoder(_DelimitedDecoder):
    """Incremental decoder of ``node_id[,seq]\\n`` lines (see the module docstring)."""

    _DELIM = b"\n"

    def __init__(self, *, max_line: int = DEFAULT_MAX_LINE, stats: ReaderStats | None = None) -> None:
        if isinstance(max_line, bool) or not isinstance(max_line, int) or max_line < 1:
            raise ValueError(f"max_line must be a positive integer, got {max_line!r}")
        self.max_line = max_line
        self.stats = stats if stats is not None else ReaderStats()
        self._buf = bytearray()
        self._discard = False

    def reset(self) -> bool:
        """Forget a partial line (counted)."""
        partial = self._discard or bool(self._buf)
        if partial:
            self.stats.partial_discarded += 1
        self._buf.clear()
        self._discard = False
        return partial

    def _absorb(self, data: bytes, start: int, stop: int) -> None:
        if self._discard or start >= stop:
            return
        self._buf += data[start:stop]
        if len(self._buf) > self.max_line + 1:  # +1: room for a trailing \r
            self.stats.malformed += 1
            log.debug("text line over %d bytes dropped", self.max_line)
            self._buf.clear()
            self._discard = True

    def _delimiter(self, events: list[MoteEvent]) -> None:
        if self._discard:
            self._discard = False
            self._buf.clear()
            return
        line = bytes(self._buf)
        self._buf.clear()
        if line.endswith(b"\r"):
            line = line[:-1]
        if len(line) > self.max_line:
            self.stats.malformed += 1
            return
        try:
            text = line.decode("utf-8")
        except UnicodeDecodeError:
            self.stats.malformed += 1
            return
        if not text.strip(" \t"):
            return  # blank line
        m = _TEXT_RE.fullmatch(text)
        if m is None:
            self.stats.malformed += 1
            log.debug("malformed text line %r", text[:40])
            return
        node_id = int(m.group(1))
        seq = None if m.group(2) is None else int(m.group(2))
        if node_id > _MAX_TEXT_NUMBER or (seq is not None and seq > _MAX_TEXT_NUMBER):
            self.stats.malformed += 1
            return
        self.stats.frames_ok += 1
        events.append(MoteEvent(node_id=node_id, seq=seq))


# ---------------------------------------------------------------------------
# Duplicate filter


class _NodeHistory:
    __slots__ = ("seen", "last_seq")

    def __init__(self) -> None:
        self.seen: OrderedDict[tuple[int, int | None], float] = OrderedDict()
        self.last_seq: int | None = None


class DuplicateFilter:
    """Drops repeats of ``(node_id, seq, counter)`` seen recently (see the module docstring).

    ``accept(event)`` returns False for a duplicate.  Per node it keeps the
    last ``window`` keys, each for at most ``max_age`` seconds of ``clock``;
    at most ``max_nodes`` nodes are tracked (least recently heard forgotten).
    """

    def __init__(
        self,
        window: int = 64,
        max_age: float = 60.0,
        *,
        max_nodes: int = 4096,
        stats: ReaderStats | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"dedup window must be a positive integer, got {window!r}")
        if not max_age > 0:
            raise ValueError(f"dedup max_age must be > 0 seconds, got {max_age!r}")
        if isinstance(max_nodes, bool) or not isinstance(max_nodes, int) or max_nodes < 1:
            raise ValueError(f"max_nodes must be a positive integer, got {max_nodes!r}")
        self.window = window
        self.max_age = float(max_age)
        self.max_nodes = max_nodes
        self.stats = stats if stats is not None else ReaderStats()
        self._clock = clock
        self._nodes: OrderedDict[int, _NodeHistory] = OrderedDict()

    def accept(self, ev: MoteEvent) -> bool:
        if ev.seq is None:
            return True
        now = self._clock()
        h = self._nodes.get(ev.node_id)
        if h is None:
            h = self._nodes[ev.node_id] = _NodeHistory()
            if len(self._nodes) > self.max_nodes:
                self._nodes.popitem(last=False)
        else:
            self._nodes.move_to_end(ev.node_id)
        if ev.seq == 0 and h.last_seq not in (None, 0):
            h.seen.clear()
            self.stats.seq_resets += 1
        seen = h.seen
        limit = now - self.max_age
        while seen:
            oldest = next(iter(seen.values()))
            if oldest > limit:
                break
            seen.popitem(last=False)
        key = (ev.seq, ev.counter)
        if key in seen:
            self.stats.duplicates += 1
            return False
        seen[key] = now
        if len(seen) > self.window:
            seen.popitem(last=False)
        h.last_seq = ev.seq
        return True
