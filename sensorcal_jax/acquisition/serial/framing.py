"""TinyOS 2.x serial framing and the text lines: constants, CRC and encoders.

Wire protocol 1: TinyOS 2.x serial framing (``--protocol tinyos``, the default)
-------------------------------------------------------------------------------
As ``tos/lib/serial`` (``SerialP.nc``, ``HdlcTranslateC.nc``, ``Serial.h``) and
``tos/system/crc.h`` of tinyos-main send it; these facts were checked against
those files.  On the wire a frame is ``0x7E <escaped body> 0x7E``.  Inside the
body 0x7E and 0x7D are sent as ``0x7D, byte ^ 0x20``; the sender escapes nothing
else.  The unescaped body, byte by byte::

    [0]       protocol   0x45 SERIAL_PROTO_PACKET_NOACK (what a mote sends)
                         0x44 SERIAL_PROTO_PACKET_ACK   (followed by 1 sequence byte)
                         0x43 SERIAL_PROTO_ACK          (an ack: sequence byte, no payload)
    ([1]      packet sequence byte, only for 0x44 / 0x43)
    then, for 0x45 / 0x44:
    +0        dispatch   0x00 TOS_SERIAL_ACTIVE_MESSAGE_ID
    +1..+2    dest       AM address, big-endian (nx_uint16; 0xFFFF broadcast)
    +3..+4    src        AM address, big-endian
    +5        length     payload length in bytes
    +6        group      AM group (TinyOS default 0x22)
    +7        type       AM type; detections use ``am_type`` (default 0x93)
    +8..      payload    ``length`` bytes
    last 2    CRC-16     over protocol .. end of payload, LOW byte first

The CRC is TinyOS ``crcByte``: CRC-16/CCITT polynomial 0x1021, initial value
0x0000, no reflection, no final XOR (the catalogue name is CRC-16/XMODEM;
``crc16(b"123456789") == 0x31C3``).  A frame quoted in the TinyOS source,
``7E 41 0E 05 04 03 02 01 00 01 8F 7E``, carries CRC 0x8F01 sent as ``01 8F``,
which the tests check.

Our detection payload (the layout :mod:`.decoders` reads; big-endian, as nesC
``nx_`` types are)::

    +0..+1    node_id    nx_uint16  the detecting mote
    +2..+3    seq        nx_uint16  per-mote sequence number, wraps at 2**16,
                                    starts at 0 after boot
    +4..+7    counter    nx_uint32  the mote's local clock ticks at detection
    +8..      ignored    (firmware may append fields)

AM type 0x93 is our choice (any free AM id works; pass ``am_type``).  Frames of
other AM types are counted in ``other_am`` and skipped.

"""

from __future__ import annotations

import struct

__all__ = [
    "HDLC_FLAG",
    "HDLC_ESCAPE",
    "SERIAL_PROTO_ACK",
    "SERIAL_PROTO_PACKET_ACK",
    "SERIAL_PROTO_PACKET_NOACK",
    "TOS_SERIAL_ACTIVE_MESSAGE_ID",
    "DEFAULT_AM_TYPE",
    "DEFAULT_GROUP",
    "DEFAULT_BAUDRATE",
    "PAYLOAD_LEN",
    "crc16",
    "crc_byte",
    "hdlc_frame",
    "encode_packet",
    "encode_frame",
    "encode_ack",
    "encode_text_line",
]

HDLC_FLAG = 0x7E
HDLC_ESCAPE = 0x7D
SERIAL_PROTO_ACK = 0x43  # 67 in Serial.h
SERIAL_PROTO_PACKET_ACK = 0x44  # 68
SERIAL_PROTO_PACKET_NOACK = 0x45  # 69
TOS_SERIAL_ACTIVE_MESSAGE_ID = 0x00
DEFAULT_AM_TYPE = 0x93  # our choice for detection messages
DEFAULT_GROUP = 0x22  # TinyOS default TOS_AM_GROUP
DEFAULT_BAUDRATE = 57600  # MIB510 with TinyOS 2.x
PAYLOAD_LEN = 8  # node_id u16, seq u16, counter u32
_HEADER = struct.Struct(">HHBBB")  # dest, src, length, group, type
_PAYLOAD = struct.Struct(">HHI")  # node_id, seq, counter

# ---------------------------------------------------------------------------
# CRC


def crc_byte(crc: int, b: int) -> int:
    """One step of TinyOS ``crcByte`` (``tos/system/crc.h``), bit by bit."""
    crc = (crc ^ (b << 8)) & 0xFFFF
    for _ in range(8):
        crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


_CRC_TABLE = tuple(crc_byte(0, i) for i in range(256))


def crc16(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-16/CCITT as TinyOS computes it (poly 0x1021, init 0, = CRC-16/XMODEM)."""
    table = _CRC_TABLE
    for b in bytes(data):
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ b]
    return crc


# ---------------------------------------------------------------------------
# Encoders (tests, simulators, firmware checks)


def _check_uint(name: str, value: object, bits: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < (1 << bits):
        raise ValueError(f"{name} must be an integer in [0, {(1 << bits) - 1}], got {value!r}")
    return value


def _escape(body: bytes) -> bytes:
    return body.replace(b"\x7d", b"\x7d\x5d").replace(b"\x7e", b"\x7d\x5e")


def hdlc_frame(body: bytes) -> bytes:
    """Frame an unescaped body as TinyOS does: append CRC (low byte first), escape, add 0x7E."""
    body = bytes(body)
    crc = crc16(body)
    return b"\x7e" + _escape(body + bytes((crc & 0xFF, crc >> 8))) + b"\x7e"


def encode_packet(
    payload: bytes,
    *,
    am_type: int = DEFAULT_AM_TYPE,
    dest: int = 0xFFFF,
    src: int = 0,
    group: int = DEFAULT_GROUP,
    protocol: int = SERIAL_PROTO_PACKET_NOACK,
    packet_seq: int = 0,
    dispatch: int = TOS_SERIAL_ACTIVE_MESSAGE_ID,
) -> bytes:
    """Encode one serial AM packet with any payload as a complete wire frame."""
    payload = bytes(payload)
    if len(payload) > 255:
        raise ValueError(f"payload must be at most 255 bytes, got {len(payload)}")
    _check_uint("am_type", am_type, 8)
    _check_uint("dest", dest, 16)
    _check_uint("src", src, 16)
    _check_uint("group", group, 8)
    _check_uint("dispatch", dispatch, 8)
    if protocol == SERIAL_PROTO_PACKET_NOACK:
        head = bytes((protocol,))
    elif protocol == SERIAL_PROTO_PACKET_ACK:
        head = bytes((protocol, _check_uint("packet_seq", packet_seq, 8)))
    else:
        raise ValueError(f"protocol must be 0x45 (PACKET_NOACK) or 0x44 (PACKET_ACK), got {protocol!r}")
    body = head + bytes((dispatch,)) + _HEADER.pack(dest, src, len(payload), group, am_type) + payload
    return hdlc_frame(body)


def encode_frame(
    node_id: int,
    seq: int,
    counter: int,
    *,
    am_type: int = DEFAULT_AM_TYPE,
    src: int | None = None,
    dest: int = 0xFFFF,
    group: int = DEFAULT_GROUP,
    protocol: int = SERIAL_PROTO_PACKET_NOACK,
    packet_seq: int = 0,
    extra: bytes = b"",
) -> bytes:
    """Encode one detection as the base station sends it (see the module docstring).

    ``src`` defaults to ``node_id`` (the AM source address the base station
    forwards); ``extra`` bytes are appended to the 8-byte payload.
    """
    _check_uint("node_id", node_id, 16)
    _check_uint("seq", seq, 16)
    _check_uint("counter", counter, 32)
    payload = _PAYLOAD.pack(node_id, seq, counter) + bytes(extra)
    return encode_packet(
        payload,
        am_type=am_type,
        dest=dest,
        src=node_id if src is None else src,
        group=group,
        protocol=protocol,
        packet_seq=packet_seq,
    )


def encode_ack(packet_seq: int) -> bytes:
    """A SERIAL_PROTO_ACK frame (what a receiver of a 0x44 packet answers)."""
    return hdlc_frame(bytes((SERIAL_PROTO_ACK, _check_uint("packet_seq", packet_seq, 8))))


def encode_text_line(node_id: int, seq: int | None = None) -> bytes:
    """``b"node_id[,seq]\\n"`` for the text protocol."""
    _check_uint("node_id", node_id, 32)
    if seq is None:
        return f"{node_id}\n".encode("ascii")
    _check_uint("seq", seq, 32)
    return f"{node_id},{seq}\n".encode("ascii")
