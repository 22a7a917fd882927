"""The event server's wire protocol (version 1): line-oriented ASCII over TCP.

Every message is one line of at most :data:`MAX_LINE` bytes ending in ``\\n``
(a trailing ``\\r`` is ignored); fields are separated by single spaces.

Client to server::

    HELLO <client_id> <token>        first line of every connection
    EV <sensor> <seq> <age>          one detection event
    IMG <sensor> <seq> <nbytes>      followed by exactly nbytes of JPEG (a snapshot)
    PING
    BYE

Server to client::

    OK <server_time> <protocol>      HELLO accepted
    ACK <sensor> <seq>               the event is durably stored (new or a duplicate)
    ACKIMG <sensor> <seq>            the snapshot is durably stored
    PONG <server_time>               sent after every earlier EV of the connection is ACKed
    ERR <code> <text...>             a bad line (the connection stays open), or a fatal
                                     error (auth, line-too-long, too-many-errors: closed)

Fields:

- ``client_id`` and ``sensor`` are labels: 1-64 characters from ``A-Z a-z 0-9 _ . : -``.
  A camera connects as its own sensor label; a serial base station connects as
  e.g. ``basestation`` and sends events for ``mote-1``, ``mote-2``, ...
- ``token`` is the deployment's shared secret (no token, no events).
- ``seq`` is a decimal integer in ``[0, 2**63)``, unique per sensor for the
  sensor's lifetime (clients keep the counter in their outbox file).  An event's
  identity is ``(sensor, seq)``: a resend after a reconnect is stored once.
- ``age`` is the number of seconds between the detection and the moment the
  line was sent, measured on the client's clock (finite, ``>= 0`` and at most the
  server's ``max_age``, default :data:`DEFAULT_MAX_AGE` = one week: a larger one is
  a client clock or unit error, and the event would be stored decades in the past).  The server
  stamps the event ``t = t_receipt - age`` on its own clock.  This keeps the
  server the single time base (thesis Ch.3 §5.1: events are time-stamped by the
  server) and still gives correct times to events a client buffered while the
  server was down; only the client clock's *rate* matters, never its offset.

An ``EV`` whose sensor and seq parse but whose age is refused gets
``ERR bad-field <text> (event <sensor> <seq> not stored)``: the client can drop that
event from its outbox, since a resend would be refused again.  Such a refusal is not a
bad line: it does not count towards the connection's error limit, and the server counts
it per client (``status``: ``refused``).

The server sends ``ACK`` only after the event is committed to disk (SQLite
WAL, ``synchronous=FULL``), so an acknowledged event survives the server being
killed.  A client must keep every event until it is acknowledged and resend
it after a reconnect.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

__all__ = [
    "MAX_LINE",
    "MAX_IMAGE_BYTES",
    "PROTOCOL_VERSION",
    "ProtocolError",
    "Hello",
    "Event",
    "Image",
    "parse_client_line",
    "format_event",
    "format_hello",
    "validate_token",
    "LABEL_RE",
    "DEFAULT_MAX_AGE",
    "refused_event",
    "refusal_reason",
]

PROTOCOL_VERSION = 1
MAX_LINE = 512
MAX_IMAGE_BYTES = 256 * 1024
MAX_SEQ = 2**63
DEFAULT_MAX_AGE = 7 * 86400.0  # seconds: one week
_LABEL_RULE = "1-64 characters from A-Z a-z 0-9 _ . : -"
_REFUSED_RE = re.compile(r"\(event (\S+) (\d+) not stored\)\s*$")
LABEL_RE = re.compile(r"^[A-Za-z0-9_.:\-]{1,64}$")
_TOKEN_RE = re.compile(r"^[\x21-\x7e]{1,256}$")


class ProtocolError(ValueError):
    """A line that does not follow the protocol; ``code`` is the ERR code sent back.  ``event`` is
    ``(sensor, seq)`` when the line is a well-formed EV the server refuses to store (its age)."""

    def __init__(self, code: str, message: str, event: tuple[str, int] | None = None):
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message
        self.event = event


@dataclass(frozen=True)
class Hello:
    client_id: str
    token: str


@dataclass(frozen=True)
class Event:
    sensor: str
    seq: int
    age: float


@dataclass(frozen=True)
class Image:
    sensor: str
    seq: int
    nbytes: int


@dataclass(frozen=True)
class Simple:
    verb: str  # PING or BYE


def _label(s: str, what: str, code: str = "bad-field") -> str:
    if not LABEL_RE.match(s):
        raise ProtocolError(code, f"{what} {s[:70]!r} is not a valid label ({_LABEL_RULE})")
    return s


def _digits(s: str) -> bool:
    return s.isascii() and s.isdigit()


def _seq(s: str) -> int:
    if not _digits(s):
        raise ProtocolError("bad-field", f"seq {s[:30]!r} is not a non-negative integer")
    if len(s) > 19 or int(s) >= MAX_SEQ:
        raise ProtocolError("bad-field", f"seq {s[:30]!r} exceeds the limit {MAX_SEQ - 1} (2**63 - 1)")
    return int(s)


def refused_event(line: bytes | str) -> tuple[str, int] | None:
    """``(sensor, seq)`` of the event an ``ERR ... (event S Q not stored)`` line refuses, else None."""
    text = line.decode("ascii", "replace") if isinstance(line, bytes) else line
    m = _REFUSED_RE.search(text) if text.startswith("ERR ") else None
    return None if m is None else (m.group(1), int(m.group(2)))


def refusal_reason(line: bytes | str) -> str:
    """The server's reason in an ``ERR <code> <text> (event S Q not stored)`` line: ``<text>``, without the
    code and the event (what a summary prints)."""
    text = line.decode("ascii", "replace") if isinstance(line, bytes) else line
    text = _REFUSED_RE.sub("", text.strip()).strip()
    parts = text.split(" ", 2)
    return parts[2] if len(parts) == 3 and parts[0] == "ERR" else text


def parse_client_line(raw: bytes, max_age: float | None = DEFAULT_MAX_AGE):
    """Decode one client line (without its ``\\n``) into a message object.

    Raises :class:`ProtocolError` with a code for anything malformed; an EV age above
    ``max_age`` seconds (None: no bound) is refused naming the event.
    """
    if raw.endswith(b"\r"):
        raw = raw[:-1]
    try:
        line = raw.decode("ascii")
    except UnicodeDecodeError:
        raise ProtocolError("bad-encoding", "line is not ASCII/UTF-8 text of the protocol") from None
    parts = line.split(" ")
    verb = parts[0]
    if verb == "EV":
        if len(parts) != 4:
            raise ProtocolError("bad-syntax", "EV needs: EV <sensor> <seq> <age>")
        sensor = _label(parts[1], "sensor")
        seq = _seq(parts[2])
        which = f"(event {sensor} {seq} not stored)"
        try:
            age = float(parts[3])
        except ValueError:
            raise ProtocolError("bad-field", f"age {parts[3][:30]!r} is not a number {which}", (sensor, seq)) from None
        if not math.isfinite(age) or age < 0:
            raise ProtocolError("bad-field", f"age {parts[3][:30]!r} must be finite and >= 0 {which}", (sensor, seq))
        if max_age is not None and age > max_age:
            raise ProtocolError(
                "bad-field",
                f"age {parts[3][:30]!r} exceeds the limit of {max_age:g} s (the server's --max-age) {which}",
                (sensor, seq),
            )
        return Event(sensor, seq, age)
    if verb == "HELLO":
        if len(parts) != 3:
            raise ProtocolError("bad-syntax", "HELLO needs: HELLO <client_id> <token>")
        cid = _label(parts[1], "client_id")
        if not _TOKEN_RE.match(parts[2]):
            raise ProtocolError("bad-field", "token must be 1-256 printable characters without spaces")
        return Hello(cid, parts[2])
    if verb == "IMG":
        if len(parts) != 4:
            raise ProtocolError("bad-syntax", "IMG needs: IMG <sensor> <seq> <nbytes>")
        sensor = _label(parts[1], "sensor")
        seq = _seq(parts[2])
        if not _digits(parts[3]):
            raise ProtocolError("bad-field", f"nbytes {parts[3][:30]!r} is not a non-negative integer")
        if len(parts[3]) > 9 or int(parts[3]) > MAX_IMAGE_BYTES:
            raise ProtocolError(
                "too-large", f"snapshot of {parts[3][:30]} bytes exceeds the limit of {MAX_IMAGE_BYTES} bytes"
            )
        n = int(parts[3])
        return Image(sensor, seq, n)
    if verb in ("PING", "BYE") and len(parts) == 1:
        return Simple(verb)
    raise ProtocolError("unknown-verb", f"unknown message {verb[:20]!r}")


def validate_token(token: object, where: str = "token") -> str:
    """Return ``token`` if the protocol can carry it, else ValueError naming ``where``."""
    if not isinstance(token, str) or not _TOKEN_RE.match(token):
        raise ValueError(f"{where} must be 1-256 printable ASCII characters without spaces")
    return token


def format_hello(client_id: str, token: str) -> bytes:
    _label(client_id, "client_id")
    validate_token(token)
    return f"HELLO {client_id} {token}\n".encode("ascii")


def format_event(sensor: str, seq: int, age: float) -> bytes:
    return f"EV {sensor} {seq} {max(0.0, age):.6f}\n".encode("ascii")
