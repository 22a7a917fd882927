"""Tests of the base-station serial reader (sensorcal_jax.acquisition.serial).

Real parts only: the decoders are fed real bytes, the reader reads pyserial's
``loop://`` port and real pseudo-terminals, and the CLI runs in a subprocess.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import signal
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sensorcal_jax.acquisition import serial as sr
from sensorcal_jax.acquisition.sink import ListSink

REPO = Path(__file__).resolve().parents[1]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("SENSORCAL_TOKEN", None)
    return env


def _wait_for(cond, timeout=5.0, step=0.01):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(step)
    return cond()


def _ev(node_id, seq, counter):
    return sr.MoteEvent(node_id=node_id, seq=seq, counter=counter, am_type=sr.DEFAULT_AM_TYPE, src=node_id)


# ---------------------------------------------------------------------------
# CRC and layout


def test_crc16_known_vectors():
    assert sr.crc16(b"123456789") == 0x31C3  # CRC-16/XMODEM check value
    assert sr.crc16(b"") == 0
    # bitwise TinyOS crcByte == table version
    data = bytes(range(256)) * 2
    c = 0
    for b in data:
        c = sr.crc_byte(c, b)
    assert c == sr.crc16(data)
    # the frame quoted in TinyOS HdlcTranslateC.nc: 7E 41 0E 05 04 03 02 01 00 01 8F 7E
    assert sr.crc16(bytes.fromhex("410E050403020100")) == 0x8F01


def test_tinyos_quoted_frame_passes_crc():
    # proto 0x41 is the pre-2.0 numbering: valid CRC, unknown protocol byte
    d = sr.TinyOSDecoder()
    assert d.feed(bytes.fromhex("7E410E050403020100018F7E")) == []
    assert d.stats.other_proto == 1 and d.stats.bad_crc == 0


def test_frame_layout_byte_by_byte():
    f = sr.encode_frame(0x0102, 0x0304, 0x05060708)
    body = bytes.fromhex("45 00 FFFF 0102 08 22 93 0102 0304 05060708")
    crc = sr.crc16(body)
    assert f == b"\x7e" + body + bytes([crc & 0xFF, crc >> 8]) + b"\x7e"
    assert sr.TinyOSDecoder().feed(f) == [_ev(0x0102, 0x0304, 0x05060708)]


def test_packet_ack_protocol_and_extra_payload():
    f = sr.encode_frame(7, 9, 11, protocol=sr.SERIAL_PROTO_PACKET_ACK, packet_seq=0x7E, extra=b"\x01\x02")
    d = sr.TinyOSDecoder()
    assert d.feed(f) == [_ev(7, 9, 11)]
    assert d.feed(sr.encode_ack(3)) == []
    assert d.stats.acks == 1 and d.stats.frames_ok == 1


def test_encoder_validates_fields():
    with pytest.raises(ValueError, match="node_id"):
        sr.encode_frame(70000, 0, 0)
    with pytest.raises(ValueError, match="counter"):
        sr.encode_frame(1, 0, -1)
    with pytest.raises(ValueError, match="protocol"):
        sr.encode_frame(1, 0, 0, protocol=0x43)


# ---------------------------------------------------------------------------
# Round trips


def _split(data: bytes, cuts: list[int]) -> list[bytes]:
    pts = sorted({c % (len(data) + 1) for c in cuts})
    out, prev = [], 0
    for p in pts + [len(data)]:
        out.append(data[prev:p])
        prev = p
    return out


@settings(max_examples=150, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 0xFFFF), st.integers(0, 0xFFFF), st.integers(0, 0xFFFFFFFF)),
        min_size=1,
        max_size=12,
    ),
    st.lists(st.integers(0, 10_000), max_size=30),
)
def test_roundtrip_random_chunks(fields, cuts):
    stream = b"".join(sr.encode_frame(n, s, c) for n, s, c in fields)
    d = sr.TinyOSDecoder()
    got = []
    for chunk in _split(stream, cuts):
        got += d.feed(chunk)
    assert got == [_ev(n, s, c) for n, s, c in fields]
    assert d.stats.frames_ok == len(fields)
    assert d.stats.bytes_in == len(stream)


def test_escaped_bytes_roundtrip():
    f = sr.encode_frame(0x7E7D, 0x7D7E, 0x7E7E7D7D)
    assert b"\x7d\x5e" in f and b"\x7d\x5d" in f
    assert b"\x7e" not in f[1:-1]
    assert sr.TinyOSDecoder().feed(f) == [_ev(0x7E7D, 0x7D7E, 0x7E7E7D7D)]
    # frames whose CRC bytes need escaping
    found = set()
    for counter in range(20000):
        body = bytes.fromhex("4500FFFF0001082293") + bytes([0, 1, 0, 2]) + counter.to_bytes(4, "big")
        crc = sr.crc16(body)
        for b in (crc & 0xFF, crc >> 8):
            if b in (0x7E, 0x7D) and b not in found:
                found.add(b)
                f = sr.encode_frame(1, 2, counter)
                # byte by byte, so the escape straddles chunk boundaries
                d = sr.TinyOSDecoder()
                got = [e for i in range(len(f)) for e in d.feed(f[i : i + 1])]
                assert got == [_ev(1, 2, counter)]
        if found == {0x7E, 0x7D}:
            break
    assert found == {0x7E, 0x7D}


# ---------------------------------------------------------------------------
# Corruption is counted, valid frames survive


def test_corrupted_frames_counted_exactly():
    good = [sr.encode_frame(i, i, 1000 + i) for i in range(1, 7)]
    bad_crc = bytearray(sr.encode_frame(50, 1, 2))
    bad_crc[12] ^= 0x01  # a payload byte
    escape_before_delim = b"\x7e\x45\x00\x7d\x7e"  # 0x7D right before 0x7E
    double_escape = b"\x7e\x45\x7d\x7d\x01\x02\x03\x7e"
    too_long = b"\x7e" + b"\x11" * 600 + b"\x7e"
    # 400 bytes on the wire, 300 unescaped > 256: caught after unescaping
    too_long_escaped = b"\x7e" + b"\x7d\x5d" * 100 + b"\x11" * 200 + b"\x7e"
    short = b"\x7e\x45\x01\x7e"
    other_am = sr.encode_frame(3, 3, 3, am_type=0x10)
    bad_len = bytearray(sr.hdlc_frame(bytes.fromhex("4500FFFF0001092293") + bytes(8)))  # length 9, 8 bytes
    short_payload = sr.encode_packet(b"\x00\x01\x00\x02", am_type=sr.DEFAULT_AM_TYPE)
    dispatch = sr.encode_packet(bytes(8), dispatch=0x02)
    stream = (
        b"junk before sync"
        + good[0]
        + bytes(bad_crc)
        + good[1]
        + escape_before_delim
        + good[2]
        + double_escape
        + too_long
        + good[3]
        + b"hello"  # garbage between frames: a 5-byte frame with a bad CRC
        + good[4]
        + too_long_escaped
        + short
        + other_am
        + bytes(bad_len)
        + short_payload
        + dispatch
        + good[5]
    )
    d = sr.TinyOSDecoder()
    got = []
    for i in range(0, len(stream), 7):
        got += d.feed(stream[i : i + 7])
    assert got == [_ev(i, i, 1000 + i) for i in range(1, 7)]
    s = d.stats
    assert s.garbage_bytes == len(b"junk before sync")
    assert (s.frames_ok, s.bad_crc, s.bad_escape, s.too_long) == (6, 2, 2, 2)
    assert (s.malformed, s.other_am, s.other_proto) == (3, 1, 1)
    assert s.bytes_in == len(stream)


def test_decoder_memory_bounded_and_reset_counts_partial():
    d = sr.TinyOSDecoder()
    d.feed(b"\x7e" + b"\x00" * 100_000)
    assert d.stats.too_long == 1 and len(d._raw) == 0
    d.feed(b"\x7e\x45\x00")
    assert d.reset() is True and d.stats.partial_discarded == 1
    assert d.reset() is False
    f = sr.encode_frame(5, 6, 7)
    assert d.feed(f) == [_ev(5, 6, 7)]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.binary(max_size=3000),
    st.lists(st.integers(0, 5000), max_size=10),
    st.integers(0, 0xFFFF),
    st.integers(0, 0xFFFF),
    st.integers(0, 0xFFFFFFFF),
)
def test_fuzz_tinyos_never_raises_and_resyncs(garbage, cuts, node, seq, counter):
    d = sr.TinyOSDecoder()
    t0 = time.monotonic()
    for chunk in _split(garbage, cuts):
        d.feed(chunk)
    got = d.feed(b"\x7e" + sr.encode_frame(node, seq, counter))
    assert time.monotonic() - t0 < 2.0
    assert got[-1:] == [_ev(node, seq, counter)]
    assert len(d._raw) <= 2 * d.max_frame


_FRAME = sr.encode_frame(0x7E7D, 0x7D7E, 0x7D7E7E7D)
_hostile = st.lists(
    st.sampled_from(
        [
            b"\x7e",
            b"\x7d",
            b"\x7d\x5e",
            b"\x45",
            b"\x44",
            b"\x43",
            b"\x00",
            b"\n",
            b"\r",
            b"1,",
            _FRAME,
            _FRAME[:7],
            _FRAME[7:],
            b"\x11" * 300,
        ]
    )
    | st.binary(max_size=16),
    max_size=60,
).map(b"".join)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    _hostile,
    st.lists(st.integers(0, 5000), max_size=10),
    st.integers(0, 0xFFFF),
    st.integers(0, 0xFFFF),
    st.integers(0, 0xFFFFFFFF),
)
def test_fuzz_tinyos_structured(garbage, cuts, node, seq, counter):
    d = sr.TinyOSDecoder()
    n_before = 0
    for chunk in _split(garbage, cuts):
        n_before += len(d.feed(chunk))
    s = d.stats
    assert n_before == s.frames_ok
    got = d.feed(b"\x7e" + sr.encode_frame(node, seq, counter))
    assert got[-1:] == [_ev(node, seq, counter)]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.one_of(st.binary(max_size=3000), _hostile),
    st.lists(st.integers(0, 5000), max_size=10),
    st.integers(0, 2**32 - 1),
    st.none() | st.integers(0, 2**32 - 1),
)
def test_fuzz_text_never_raises_and_resyncs(garbage, cuts, node, seq):
    d = sr.TextLineDecoder()
    for chunk in _split(garbage, cuts):
        d.feed(chunk)
    got = d.feed(b"\n" + sr.encode_text_line(node, seq))
    assert got[-1:] == [sr.MoteEvent(node_id=node, seq=seq)]
    assert len(d._buf) <= d.max_line + 1


# ---------------------------------------------------------------------------
# Text protocol


def test_text_lines():
    d = sr.TextLineDecoder()
    stream = (
        b"12\n"
        b"13,7\r\n"
        b"\n\r\n   \n"  # blank lines: ignored
        b" 14 , 8 \n"
        b"abc\n"  # junk
        b"1,2,3\n"
        b"-1\n"
        b"1.5\n"
        + "\u0661\u0662\n".encode()  # Arabic-Indic digits: not ASCII decimal
        + b"\xff\xfe\n"  # invalid UTF-8
        + b"9" * 200
        + b"\n"  # over-long line
        + b"4294967296\n"  # 2**32: out of range
        + b"4294967295,0\n"
        + b"15\r\r\n"  # embedded CR
        + b"007,0010\n"
    )
    got = []
    for i in range(len(stream)):  # byte by byte
        got += d.feed(stream[i : i + 1])
    assert got == [
        sr.MoteEvent(12),
        sr.MoteEvent(13, 7),
        sr.MoteEvent(14, 8),
        sr.MoteEvent(4294967295, 0),
        sr.MoteEvent(7, 10),
    ]
    assert d.stats.frames_ok == 5
    assert d.stats.malformed == 9
    d2 = sr.TextLineDecoder()
    assert d2.feed(stream) == got and d2.stats.malformed == 9


def test_text_exactly_max_line():
    d = sr.TextLineDecoder(max_line=8)
    assert d.feed(b"    1234\r\n") == [sr.MoteEvent(1234)]
    assert d.feed(b"     1234\n") == [] and d.stats.malformed == 1
    assert d.feed(b"1\n") == [sr.MoteEvent(1)]


# ---------------------------------------------------------------------------
# Duplicates, reboots, allowed nodes


class FakeClock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


def test_dedup_window_and_age():
    clock = FakeClock()
    f = sr.DuplicateFilter(window=4, max_age=10.0, clock=clock)
    assert f.accept(_ev(1, 1, 5))
    assert not f.accept(_ev(1, 1, 5))  # retransmission
    assert f.accept(_ev(2, 1, 5))  # other node
    assert f.accept(_ev(1, 1, 6))  # same seq, other counter: a different event
    for s in range(2, 6):
        assert f.accept(_ev(1, s, 5))
    assert f.accept(_ev(1, 1, 5))  # fell out of the 4-entry window
    assert not f.accept(_ev(1, 5, 5))
    clock.t += 11
    assert f.accept(_ev(1, 5, 5))  # older than max_age
    assert f.stats.duplicates == 2
    assert f.accept(sr.MoteEvent(3)) and f.accept(sr.MoteEvent(3))  # no seq: nothing to compare


def test_reboot_tinyos_counter_differs():
    f = sr.DuplicateFilter(window=64, max_age=3600.0, clock=FakeClock())
    for s in range(64):
        assert f.accept(_ev(1, s, 100 + s))
    # reboot: seq restarts at 0 with a fresh, small counter
    for s in range(64):
        assert f.accept(_ev(1, s, 3 + s)), s
    assert f.stats.duplicates == 0


def test_reboot_text_seq_reset():
    f = sr.DuplicateFilter(window=64, max_age=3600.0, clock=FakeClock())
    for s in range(10):
        assert f.accept(sr.MoteEvent(4, s))
    assert not f.accept(sr.MoteEvent(4, 9))  # retransmission of the last one
    for s in range(10):  # reboot within the age limit, inside the window
        assert f.accept(sr.MoteEvent(4, s)), s
    assert not f.accept(sr.MoteEvent(4, 9))
    assert f.accept(sr.MoteEvent(4, 0))  # another reboot
    assert not f.accept(sr.MoteEvent(4, 0))  # seq 0 right after seq 0 is a repeat
    assert f.stats.seq_resets == 2 and f.stats.duplicates == 3


def test_reader_process_dedup_and_allowed_nodes(caplog):
    sink = ListSink()
    r = sr.SerialReader("loop://", sink=sink, allowed_nodes={1, 2}, clock=lambda: 1234.5)
    frames = [
        sr.encode_frame(1, 0, 10),
        sr.encode_frame(1, 0, 10),
        sr.encode_frame(99, 0, 10),
        sr.encode_frame(2, 0, 11),
        sr.encode_frame(99, 1, 10),
    ]
    with caplog.at_level(logging.WARNING, logger="sensorcal_jax.acquisition.serial"):
        out = r.process(b"".join(frames))
    assert [e.node_id for e in out] == [1, 2]
    assert [(e.sensor, e.t_detect) for e in sink.events] == [("mote-1", 1234.5), ("mote-2", 1234.5)]
    assert r.stats.duplicates == 1 and r.stats.unknown_node == 2 and r.stats.submitted == 2
    msgs = [rec.getMessage() for rec in caplog.records if "unknown node" in rec.getMessage()]
    assert len(msgs) == 1 and "99" in msgs[0]  # rate limited per id


def test_reader_validates_arguments():
    with pytest.raises(ValueError, match="protocol"):
        sr.SerialReader("loop://", protocol="xml", sink=ListSink())
    with pytest.raises(ValueError, match="sensor label"):
        sr.SerialReader("loop://", sink=ListSink(), prefix="mote ")
    with pytest.raises(ValueError, match="sink"):
        sr.SerialReader("loop://")


def test_sink_error_counted_not_raised():
    class Broken:
        def submit(self, sensor, t):
            raise RuntimeError("disk full")

    r = sr.SerialReader("loop://", sink=Broken())
    assert r.process(sr.encode_frame(1, 1, 1)) == []
    assert r.stats.sink_errors == 1


# ---------------------------------------------------------------------------
# Through real ports


def test_loop_port_tinyos():
    sink = ListSink()
    r = sr.SerialReader("loop://", sink=sink, read_timeout=0.05)
    assert r.open()
    t0 = time.time()
    r.port.write(
        b"\x00\xff"
        + sr.encode_frame(1, 1, 5)
        + sr.encode_frame(2, 1, 6)
        + sr.encode_frame(1, 1, 5)
        + sr.encode_frame(3, 9, 7)
    )
    stats = r.run(max_events=3, duration=5.0)
    t1 = time.time()
    r.close()
    assert [e.sensor for e in sink.events] == ["mote-1", "mote-2", "mote-3"]
    assert all(t0 <= e.t_detect <= t1 for e in sink.events)
    assert stats.duplicates == 1 and stats.garbage_bytes == 2 and stats.opens == 1


def test_loop_port_text_and_duration():
    sink = ListSink()
    with sr.SerialReader("loop://", protocol="text", prefix="esp-", sink=sink, read_timeout=0.05) as r:
        assert r.open()
        r.port.write(b"5,1\r\nbad\n6\n")
        t = time.monotonic()
        stats = r.run(duration=0.4)
        assert 0.3 < time.monotonic() - t < 2.0
    assert [e.sensor for e in sink.events] == ["esp-5", "esp-6"]
    assert stats.malformed == 1


def _new_pty():
    master, slave = os.openpty()
    tty.setraw(slave)
    return master, slave, os.ttyname(slave)


def test_pty_port_vanishes_and_comes_back(tmp_path, caplog):
    # A symlink plays the udev name (/dev/serial/by-id/...): it disappears on unplug.
    link = tmp_path / "ttyMOTE"
    master, slave, name = _new_pty()
    os.symlink(name, link)
    sink = ListSink()
    r = sr.SerialReader(str(link), sink=sink, read_timeout=0.1, reopen_initial=0.05, reopen_max=0.2)
    stop = threading.Event()
    th = threading.Thread(target=r.run, kwargs={"stop_event": stop}, daemon=True)
    caplog.set_level(logging.INFO, logger="sensorcal_jax.acquisition.serial")
    master2 = slave2 = None
    try:
        th.start()
        assert _wait_for(lambda: r.stats.opens >= 1)
        first = b"".join(sr.encode_frame(n, 0, n) for n in (1, 2, 3))
        os.write(master, first)
        assert _wait_for(lambda: len(sink.events) == 3)
        # unplug: the pty master closes with half a frame in flight, the name goes away
        os.write(master, sr.encode_frame(4, 0, 4)[:9])
        assert _wait_for(lambda: r.stats.bytes_in >= len(first) + 9)
        os.unlink(link)
        os.close(master)
        master = None
        os.close(slave)
        slave = None
        assert _wait_for(lambda: r.stats.read_errors >= 1 and r.stats.reopen_attempts >= 3)
        assert th.is_alive() and len(sink.events) == 3
        assert r.stats.partial_discarded == 1
        # plug back in
        master2, slave2, name2 = _new_pty()
        os.symlink(name2, link)
        assert _wait_for(lambda: r.stats.opens >= 2)
        os.write(master2, sr.encode_frame(4, 1, 44) + sr.encode_frame(5, 0, 5))
        assert _wait_for(lambda: len(sink.events) == 5)
        t = time.monotonic()
        stop.set()
        th.join(2.0)
        assert not th.is_alive() and time.monotonic() - t < 1.0
    finally:
        stop.set()
        th.join(2.0)
        r.close()
        for fd in (master, slave, master2, slave2):
            if fd is not None:
                os.close(fd)
    assert [e.sensor for e in sink.events] == ["mote-1", "mote-2", "mote-3", "mote-4", "mote-5"]
    delays = [
        float(m.group(1))
        for rec in caplog.records
        if (m := re.search(r"retrying serial port .* in ([0-9.]+) s", rec.getMessage()))
    ]
    assert delays[:3] == [0.05, 0.1, 0.2] and max(delays) == 0.2
    assert any("cannot open serial port" in rec.getMessage() for rec in caplog.records)


def test_bad_url_is_a_configuration_error():
    r = sr.SerialReader("nosuchscheme://x", sink=ListSink())
    with pytest.raises(ValueError):
        r.run(duration=1.0)


def test_stop_event_during_backoff():
    r = sr.SerialReader("/nonexistent/ttyNOPE", sink=ListSink(), reopen_initial=5.0, reopen_max=5.0)
    stop = threading.Event()
    th = threading.Thread(target=r.run, kwargs={"stop_event": stop}, daemon=True)
    th.start()
    assert _wait_for(lambda: r.stats.reopen_attempts >= 1)
    t = time.monotonic()
    stop.set()
    th.join(2.0)
    assert not th.is_alive() and time.monotonic() - t < 1.0


# ---------------------------------------------------------------------------
# Command line


def test_module_imports_pyserial_not_jax():
    code = (
        "import sys, sensorcal_jax.acquisition.serial as m; "
        "assert m.serial.__name__ == 'serial' and hasattr(m.serial, 'serial_for_url'); "
        "assert 'jax' not in sys.modules, 'jax imported'; print('ok')"
    )
    out = subprocess.run([sys.executable, "-c", code], env=_env(), cwd=REPO, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_cli_help():
    out = subprocess.run(
        [sys.executable, "-m", "sensorcal_jax.acquisition.serial", "--help"],
        env=_env(),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 0, out.stderr
    for opt in (
        "--baud",
        "--protocol",
        "--prefix",
        "--server",
        "--token",
        "--token-file",
        "--client-id",
        "--outbox",
        "--events-csv",
        "--am-type",
        "--stats-interval",
    ):
        assert opt in out.stdout


def test_cli_server_needs_token():
    out = subprocess.run(
        [sys.executable, "-m", "sensorcal_jax.acquisition.serial", "loop://", "--server", "localhost:7070"],
        env=_env(),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 2 and "token" in out.stderr


def _read_rows(path):
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    return lines


@contextlib.contextmanager
def serial_process(*args, env=None):
    """The serial command line reading a fresh pty: yields (process, pty master fd)."""
    master, slave, name = _new_pty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "sensorcal_jax.acquisition.serial", name, *args],
        env=env or _env(),
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        yield proc, master
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        os.close(master)
        os.close(slave)


def feed_until(proc, master, data, done=lambda: False, timeout=20.0):
    """Write ``data`` every 0.2 s until ``done()`` or the process ends (the reader flushes its
    input when it opens the port, so the first writes may be lost; dedup keeps repeats out)."""
    t_end = time.monotonic() + timeout
    while not done() and time.monotonic() < t_end and proc.poll() is None:
        os.write(master, data)
        time.sleep(0.2)
    return done()


def stop_with(proc, sig, within):
    """Send ``sig``; the process must exit within ``within`` seconds; returns its stderr."""
    t = time.monotonic()
    proc.send_signal(sig)
    _out, err = proc.communicate(timeout=within + 5)
    assert time.monotonic() - t < within
    return err


def test_cli_events_csv_through_pty(tmp_path):
    csv_path = tmp_path / "events.csv"
    frames = b"".join(sr.encode_frame(n, 7, 100 * n) for n in (1, 2, 3))
    with serial_process(
        "--events-csv", str(csv_path), "--max-events", "3", "--duration", "20", "--stats-interval", "0"
    ) as (proc, master):
        feed_until(proc, master, frames)
        _out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    rows = _read_rows(csv_path)
    assert rows[0] == "time,sensor"
    assert sorted(r.split(",")[1] for r in rows[1:]) == ["mote-1", "mote-2", "mote-3"]
    assert all(abs(float(r.split(",")[0]) - time.time()) < 60 for r in rows[1:])
    assert "serial reader stats:" in err and "submitted=3" in err


def test_cli_text_sigint_prints_stats(tmp_path):
    csv_path = tmp_path / "events.csv"
    with serial_process("--protocol", "text", "--events-csv", str(csv_path), "--prefix", "esp-") as (proc, master):
        assert feed_until(proc, master, b"42,1\r\n", lambda: len(_read_rows(csv_path)) == 2)
        err = stop_with(proc, signal.SIGINT, within=3)
    assert proc.returncode == 0, err
    assert _read_rows(csv_path)[1].endswith(",esp-42")
    assert "serial reader stats:" in err and "submitted=1" in err
