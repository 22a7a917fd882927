"""Issue 15 items 5, 9, 10 (event server): absurd ages, CLI errors instead of tracebacks, one server per
database, messages that name the real problem; a property test of the wire protocol on a live server."""

from __future__ import annotations

import logging
import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest
from acquisition_raw import TOKEN, Raw
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sensorcal_jax.acquisition.client import EventClient
from sensorcal_jax.acquisition.protocol import (
    MAX_IMAGE_BYTES,
    Event,
    Hello,
    Image,
    ProtocolError,
    Simple,
    parse_client_line,
    refused_event,
)
from sensorcal_jax.acquisition.server import ServerThread
from sensorcal_jax.acquisition.store import status_report

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _events(db):
    con = sqlite3.connect(db)
    try:
        return con.execute("SELECT sensor, seq, t FROM events ORDER BY id").fetchall()
    finally:
        con.close()


@pytest.fixture
def server(tmp_path):
    st_ = ServerThread(tmp_path / "events.db", TOKEN, port=0, hello_timeout=5.0, idle_timeout=5.0, max_errors=3)
    st_.start()
    yield st_
    st_.stop()


def _cli(*args, env=None, timeout=60):
    return subprocess.run(
        [sys.executable, "-m", "sensorcal_jax.acquisition.server", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=dict(os.environ, SENSORCAL_TOKEN=TOKEN, **(env or {})),
    )


def _one_error_line(p):
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert "Traceback" not in p.stderr
    errs = [l for l in p.stderr.splitlines() if l.startswith("error: ")]
    assert len(errs) == 1, p.stderr
    return errs[0]


# -- item 5 ----------------------------------------------------------------------------------------------------
def test_absurd_ages_are_refused_and_not_stored(server):
    r = Raw(server.port)
    assert r.hello().startswith(b"OK ")
    r.send(b"EV cam 1 1e12\nEV cam 2 604801\nEV cam 3 1.5\nPING\n")
    a, b = r.line(), r.line()
    assert a == (
        b"ERR bad-field age '1e12' exceeds the limit of 604800 s (the server's --max-age) (event cam 1 not stored)\n"
    )
    assert b.startswith(b"ERR bad-field age '604801' exceeds") and refused_event(b) == ("cam", 2)
    assert r.line() == b"ACK cam 3\n" and r.line().startswith(b"PONG ")
    r.close()
    rows = _events(server.server.db_path)
    assert [(s, q) for s, q, _ in rows] == [("cam", 3)]
    assert abs(rows[0][2] - (time.time() - 1.5)) < 60


def test_the_client_drops_an_event_the_server_refuses_for_good(server, tmp_path):
    c = EventClient("127.0.0.1", server.port, "cam", TOKEN, outbox=tmp_path / "ob.db", backoff_max=0.2)
    c.submit("cam", time.time() - 30 * 86400)  # a month old: over the one-week bound
    c.submit("cam", time.time() - 1.0)
    assert c.flush(10), c.stats
    assert c.stats["refused"] == 1 and c.stats["acked"] == 1 and c.pending == 0
    c.close()
    assert len(_events(server.server.db_path)) == 1
    con = sqlite3.connect(tmp_path / "ob.db")
    try:
        assert con.execute("SELECT count(*) FROM outbox").fetchone()[0] == 0  # not kept for a resend
    finally:
        con.close()


# -- item 9 ----------------------------------------------------------------------------------------------------
def test_export_into_a_missing_directory_is_one_error_line(tmp_path, server):
    p = _cli("export", "--db", str(server.server.db_path), "--out", str(tmp_path / "no" / "such" / "x.csv"))
    e = _one_error_line(p)
    assert f"directory {str(tmp_path / 'no' / 'such')!r} does not exist" in e
    assert not (tmp_path / "no").exists()


def _serve(db, port="0"):
    p = subprocess.Popen(
        [sys.executable, "-m", "sensorcal_jax.acquisition.server", "serve", "--db", str(db), "--port", port],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, SENSORCAL_TOKEN=TOKEN),
    )
    line = p.stdout.readline()
    assert line.startswith("listening on "), (line, p.stderr.read() if p.poll() is not None else "")
    return p, int(line.split()[2].rsplit(":", 1)[1])


def test_one_server_per_database_and_status_never_names_a_dead_one(tmp_path):
    db = tmp_path / "events.db"
    first, port = _serve(db)
    try:
        p = _cli("serve", "--db", str(db), "--port", "0", timeout=30)
        e = _one_error_line(p)
        assert f"is in use by another server (pid {first.pid}" in e
        busy = _cli("serve", "--db", str(tmp_path / "other.db"), "--port", str(port), timeout=30)
        assert "address already in use" in _one_error_line(busy)
        st = _cli("status", "--db", str(db))
        assert st.returncode == 0 and st.stdout.startswith(f"server: running (pid {first.pid}")
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait(10)
    # killed a moment ago: its last heartbeat is fresh, but its lock is gone
    rep = status_report(db)
    assert rep["server"]["running"] is False and rep["server"]["heartbeat_age_s"] < 10
    st = _cli("status", "--db", str(db))
    assert st.stdout.startswith("server: not running")
    again, _ = _serve(db)  # and the file is free for the next server
    again.send_signal(signal.SIGTERM)
    assert again.wait(20) == 0


# -- item 10 ---------------------------------------------------------------------------------------------------
def test_messages_name_the_real_problem(server, caplog, tmp_path):
    caplog.set_level(logging.DEBUG, logger="sensorcal_jax.acquisition.server")
    r = Raw(server.port)
    assert r.hello(cid="b@d") == (
        b"ERR auth bad HELLO: client_id 'b@d' is not a valid label (1-64 characters from A-Z a-z 0-9 _ . : -)\n"
    )
    r.close()
    r = Raw(server.port)
    assert r.hello(token="wrong") == b"ERR auth wrong token\n"
    r.close()
    r = Raw(server.port)
    assert r.hello().startswith(b"OK ")
    r.send(b"IMG cam 1 999999999999\n")
    assert r.line() == b"ERR too-large snapshot of 999999999999 bytes exceeds the limit of %d bytes\n" % MAX_IMAGE_BYTES
    r.send(b"EV cam 99999999999999999999 0\n")
    assert r.line() == b"ERR bad-field seq '99999999999999999999' exceeds the limit 9223372036854775807 (2**63 - 1)\n"
    r.send(b"EV cam x 0\nEV cam y 0\n")  # errors 3 and 4: the limit is 3
    assert r.line().startswith(b"ERR bad-field seq 'x'")
    assert r.line() == b"ERR too-many-errors more than 3 bad lines on this connection (the limit), closing\n"
    assert r.line() == b""
    r.close()
    with ServerThread(tmp_path / "idle.db", TOKEN, port=0, idle_timeout=0.5) as idle:
        r = Raw(idle.port)
        assert r.hello().startswith(b"OK ")
        assert r.line() == b"ERR timeout connection idle\n"  # silent for idle_timeout = 0.5 s
        r.close()
        time.sleep(0.1)
    text = caplog.text
    assert "bad HELLO: client_id 'b@d'" in text and "wrong token" in text
    assert "more than 3 bad lines" in text and "closed idle connection" in text and "silent for 0.5 s" in text
    assert "bad line b'EV cam x 0'" in text  # DEBUG (serve -v)


# -- the property test of the wire protocol ----------------------------------------------------------------------
_VALID_LINES = [b"EV cam-1 12 0.25", b"EV mote:3 0 0", b"EV a.b 7 3600.5", b"PING", b"HELLO cam-1 tok", b"IMG cam 5 10"]
_CODES = {"bad-field", "bad-syntax", "bad-encoding", "unknown-verb", "too-large"}
_NAMES = ("sensor", "seq", "age", "client_id", "token", "nbytes", "needs", "snapshot", "message", "line")


@st.composite
def _line_mutation(draw):
    line = bytearray(draw(st.sampled_from(_VALID_LINES)))
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["flip", "insert", "delete", "token"]))
        start = 0 if draw(st.integers(0, 4)) == 0 else min(bytes(line).find(b" ") + 1, len(line))  # mostly fields
        i = draw(st.integers(min(start, max(len(line) - 1, 0)), max(len(line) - 1, 0)))
        if kind == "flip" and line:
            line[i] = draw(st.integers(0, 255))
        elif kind == "insert":
            line[i:i] = draw(
                st.sampled_from(
                    [
                        b" ",
                        b"  ",
                        b"-",
                        b"1e400",
                        b"nan",
                        b"inf",
                        b"\r",
                        b"\xff",
                        b"9" * 25,
                        b"-1",
                        b"1e12",
                        b"0x10",
                        b"\t",
                        b"\x00",
                    ]
                )
            )
        elif kind == "delete" and line:
            del line[i]
        elif kind == "token":
            parts = bytes(line).split(b" ")
            j = draw(st.integers(0, len(parts) - 1))
            parts[j] = draw(st.sampled_from([b"", b"a" * 70, b"inf", b"1e300", b"+3", b"\xc3\xa9", b"BYE"]))
            line = bytearray(b" ".join(parts))
    return bytes(line).replace(b"\n", b"")


def _predict(raw):
    try:
        return parse_client_line(raw)
    except ProtocolError as e:
        return e


@settings(max_examples=300, deadline=1000)
@given(_line_mutation())
def test_wire_mutations_parse_to_a_message_or_an_error_naming_a_field(raw):
    msg = _predict(raw)
    if isinstance(msg, ProtocolError):
        assert msg.code in _CODES and any(n in msg.message for n in _NAMES), msg
    else:
        assert isinstance(msg, (Event, Hello, Image, Simple))
        if isinstance(msg, Event):
            assert msg.age >= 0 and msg.age <= 7 * 86400 and 0 <= msg.seq < 2**63


@settings(
    max_examples=60, deadline=5000, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)
@given(st.lists(_line_mutation(), min_size=1, max_size=4))
def test_a_live_server_answers_every_mutated_line_and_never_hangs(server, lines):
    """Each line gets exactly the answer parse_client_line predicts, then PING gets PONG: no hang, no crash,
    nothing stored that was refused."""
    server.server.max_errors = 10_000
    r = Raw(server.port, timeout=5.0)
    try:
        assert r.hello().startswith(b"OK ")
        for raw in lines:
            msg = _predict(raw)
            if isinstance(msg, Image) or (isinstance(msg, Simple) and msg.verb == "BYE"):
                continue  # an IMG waits for its bytes, BYE closes: not line-by-line answers
            r.send(raw + b"\n")
            got = r.line()
            if isinstance(msg, ProtocolError):
                assert got.startswith(b"ERR " + msg.code.encode() + b" "), (raw, got)
            elif isinstance(msg, Event):
                assert got == b"ACK %s %d\n" % (msg.sensor.encode(), msg.seq), (raw, got)
            elif isinstance(msg, Hello):
                assert got == b"ERR bad-syntax already authenticated\n", (raw, got)
            else:
                assert got.startswith(b"PONG "), (raw, got)
        r.send(b"PING\n")
        assert r.line().startswith(b"PONG ")
    finally:
        r.close()
