"""The event server and client with real sockets on loopback, real SQLite files,
and a real server process killed with SIGKILL."""

from __future__ import annotations

import os
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time

import pytest
from acquisition_raw import TOKEN, Raw
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sensorcal_jax.acquisition.client import EventClient
from sensorcal_jax.acquisition.protocol import (
    MAX_LINE,
    Event,
    Hello,
    ProtocolError,
    parse_client_line,
)
from sensorcal_jax.acquisition.server import ServerThread, load_token
from sensorcal_jax.acquisition.store import export_csv, status_report


def _events(db):
    con = sqlite3.connect(db)
    try:
        return con.execute("SELECT sensor, seq, t, t_recv, client FROM events ORDER BY id").fetchall()
    finally:
        con.close()


@pytest.fixture
def server(tmp_path):
    st_ = ServerThread(
        tmp_path / "events.db", TOKEN, port=0, hello_timeout=2.0, idle_timeout=3.0, snapshot_dir=tmp_path / "snaps"
    )
    st_.start()
    yield st_
    st_.stop()


# --- protocol -------------------------------------------------------------------------
def test_parse_valid_lines():
    assert parse_client_line(b"HELLO cam-1 abc") == Hello("cam-1", "abc")
    assert parse_client_line(b"EV cam-1 12 0.25\r") == Event("cam-1", 12, 0.25)
    assert parse_client_line(b"PING").verb == "PING"


@pytest.mark.parametrize(
    "line,code",
    [
        (b"EV cam 1", "bad-syntax"),
        (b"EV cam -1 0.0", "bad-field"),
        (b"EV cam 1 nan", "bad-field"),
        (b"EV cam 1 -3", "bad-field"),
        (b"EV cam 1 inf", "bad-field"),
        (b"EV c\xc3\xa9m 1 0", "bad-encoding"),
        (b"EV has space 1 0", "bad-syntax"),
        (b"EV " + b"x" * 65 + b" 1 0", "bad-field"),
        (b"EV cam 99999999999999999999 0", "bad-field"),
        (b"DROP TABLE", "unknown-verb"),
        (b"IMG cam 1 999999999", "too-large"),
        (b"\xff\xfe", "bad-encoding"),
    ],
)
def test_parse_rejects_bad_lines(line, code):
    with pytest.raises(ProtocolError) as e:
        parse_client_line(line)
    assert e.value.code == code


def test_token_sources(tmp_path, monkeypatch):
    monkeypatch.delenv("SENSORCAL_TOKEN", raising=False)
    with pytest.raises(ValueError, match="no token"):
        load_token()
    db = str(tmp_path / "x.db")
    t1 = load_token(create_beside=db)
    assert os.stat(db + ".token").st_mode & 0o077 == 0
    assert load_token(create_beside=db) == t1  # reused
    monkeypatch.setenv("SENSORCAL_TOKEN", " fromenv\n")
    assert load_token() == "fromenv"
    assert load_token(create_beside=db) == "fromenv"  # the environment comes before <db>.token
    (tmp_path / "tok").write_text("fromfile\n")
    assert load_token(token_file=str(tmp_path / "tok")) == "fromfile"  # a file comes before it too
    assert load_token(token="flag") == "flag"
    with pytest.raises(ValueError, match="not both"):
        load_token(token="flag", token_file=str(tmp_path / "tok"))
    with pytest.raises(ValueError, match="does not exist"):
        load_token(token_file=str(tmp_path / "missing"))
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(ValueError, match="is empty"):
        load_token(token_file=str(tmp_path / "empty"))
    (tmp_path / "two").write_text("two words\n")
    with pytest.raises(ValueError, match="printable"):
        load_token(token_file=str(tmp_path / "two"))
    with pytest.raises(ValueError, match="cannot be read"):
        load_token(token_file=str(tmp_path))  # a directory
    with pytest.raises(ValueError, match="--token must"):
        load_token(token="")


# --- the happy path, with the time correction -------------------------------------------
def test_events_stored_once_with_server_time(server, tmp_path):
    c = EventClient("127.0.0.1", server.port, "cam-a", TOKEN, outbox=tmp_path / "ob.db")
    now = time.time()
    seqs = [c.submit("cam-a", now - 5.0), c.submit("cam-a", now - 1.0), c.submit("cam-b", now)]
    assert seqs == [0, 1, 0]
    assert c.flush(10)
    c.close()
    rows = _events(server.server.db_path)
    assert [(r[0], r[1]) for r in rows] == [("cam-a", 0), ("cam-a", 1), ("cam-b", 0)]
    # t = receipt time - age: equals the detection time up to the transit delay
    for r, dt in zip(rows, (5.0, 1.0, 0.0)):
        assert abs(r[2] - (now - dt)) < 0.5
        assert r[3] >= r[2]
    assert {r[4] for r in rows} == {"cam-a"}


def test_many_concurrent_clients(server):
    n_clients, n_ev = 20, 150
    clients = [EventClient("127.0.0.1", server.port, f"c{i}", TOKEN, window=16) for i in range(n_clients)]

    def work(c):
        for _ in range(n_ev):
            c.submit(c.client_id, time.time())

    ths = [threading.Thread(target=work, args=(c,)) for c in clients]
    for t in ths:
        t.start()
    for t in ths:
        t.join()
    for c in clients:
        assert c.flush(30), c.stats
        c.close()
    rows = _events(server.server.db_path)
    assert len(rows) == n_clients * n_ev
    assert len({(r[0], r[1]) for r in rows}) == len(rows)
    per = {}
    for r in rows:
        per.setdefault(r[0], []).append(r[1])
    assert set(per) == {f"c{i}" for i in range(n_clients)}
    assert all(len(v) == n_ev for v in per.values())


# --- authentication -------------------------------------------------------------------------
def test_wrong_token_rejected_nothing_stored(server):
    r = Raw(server.port)
    assert r.hello(token="wrong").startswith(b"ERR auth")
    try:
        r.send(b"EV cam 1 0.0\n")
    except OSError:
        pass
    assert r.line() == b""  # closed by the server
    r.close()
    r = Raw(server.port)
    r.send(b"EV cam 1 0.0\n")  # no HELLO at all
    assert r.line().startswith(b"ERR auth")
    r.close()
    c = EventClient("127.0.0.1", server.port, "intruder", "not-the-token", backoff_max=0.2)
    c.submit("intruder", time.time())
    assert not c.flush(1.5)
    assert c.stats["auth_failed"]
    c.close(timeout=0.1)
    time.sleep(0.2)
    assert _events(server.server.db_path) == []
    rep = status_report(server.server.db_path)
    assert any(cl["client_id"] == "intruder" and cl["n_rejected"] >= 1 for cl in rep["clients"])
    assert server.server.stats["rejected"] >= 3


# --- bad input on an authenticated connection -----------------------------------------------
def test_bad_lines_get_errors_and_connection_survives(server):
    r = Raw(server.port)
    assert r.hello().startswith(b"OK ")
    r.send(b"EV cam 1 0.0\n")
    assert r.line() == b"ACK cam 1\n"
    r.send(b"EV cam \xff\xfe 0.0\n")
    assert r.line().startswith(b"ERR bad-encoding")
    r.send(b"EV cam 2 nan\n")
    assert r.line().startswith(b"ERR bad-field")
    r.send(b"WHAT\n")
    assert r.line().startswith(b"ERR unknown-verb")
    r.send(b"EV cam 2 0.5\nPING\n")
    assert r.line() == b"ACK cam 2\n"
    assert r.line().startswith(b"PONG ")
    r.send(b"EV cam 2 0.5\n")  # a resend: acknowledged again, stored once
    assert r.line() == b"ACK cam 2\n"
    r.close()
    rows = _events(server.server.db_path)
    assert [(s, q) for s, q, *_ in rows] == [("cam", 1), ("cam", 2)]


def test_oversized_line_closes_but_keeps_earlier_events(server):
    r = Raw(server.port)
    assert r.hello().startswith(b"OK ")
    r.send(b"EV cam 7 0.0\n")
    assert r.line() == b"ACK cam 7\n"
    r.send(b"EV cam 8 " + b"1" * (MAX_LINE * 4) + b"\n")
    assert r.line().startswith(b"ERR line-too-long")
    assert r.line() == b""
    r.close()
    assert [(s, q) for s, q, *_ in _events(server.server.db_path)] == [("cam", 7)]
    assert server.server.stats["closed_oversize"] == 1


def test_too_many_errors_closes(server):
    r = Raw(server.port)
    assert r.hello().startswith(b"OK ")
    r.send(b"junk\n" * (server.server.max_errors + 1))
    lines = [r.line() for _ in range(server.server.max_errors + 2)]
    assert lines[-2].startswith(b"ERR too-many-errors")
    assert lines[-1] == b""


def test_half_open_and_idle_connections_are_closed(server):
    t0 = time.monotonic()
    r = Raw(server.port)  # says nothing at all
    assert r.line() == b"ERR timeout connection idle\n"
    assert r.line() == b""
    assert 1.5 < time.monotonic() - t0 < 6
    r = Raw(server.port, timeout=10)
    r.hello()
    r.send(b"HELLO again x")  # half a line, then silence
    t0 = time.monotonic()
    assert r.line().startswith(b"ERR timeout")
    assert 2.5 < time.monotonic() - t0 < 8
    assert server.server.stats["closed_idle"] == 2


def test_disconnect_mid_message_drops_only_the_partial_line(server):
    r = Raw(server.port)
    r.hello()
    r.send(b"EV cam 1 0.0\nEV cam 2 0.")
    assert r.line() == b"ACK cam 1\n"
    r.close()
    time.sleep(0.3)
    assert [(s, q) for s, q, *_ in _events(server.server.db_path)] == [("cam", 1)]
    # the server is still fine
    r = Raw(server.port)
    assert r.hello().startswith(b"OK ")
    r.close()


def test_snapshot_upload(server, tmp_path):
    r = Raw(server.port)
    r.hello()
    data = bytes(range(256)) * 10
    r.send(b"IMG cam 3 %d\n" % len(data) + data + b"PING\n")
    assert r.line() == b"ACKIMG cam 3\n"
    assert r.line().startswith(b"PONG")
    r.close()
    assert (tmp_path / "snaps" / "cam_3.jpg").read_bytes() == data
    r = Raw(server.port)  # a snapshot cut short by a disconnect: nothing stored, server fine
    r.hello()
    r.send(b"IMG cam 4 1000\n" + b"x" * 10)
    r.close()
    time.sleep(0.3)
    assert not (tmp_path / "snaps" / "cam_4.jpg").exists()
    r = Raw(server.port)
    assert r.hello().startswith(b"OK ")
    r.close()


# --- fuzz: random bytes never crash or hang the server, valid input still accepted ----------
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(junk=st.binary(max_size=2000), authed=st.booleans())
def test_fuzz_random_bytes(server, junk, authed):
    r = Raw(server.port, timeout=10)
    if authed:
        assert r.hello().startswith(b"OK ")
    try:
        r.send(junk + b"\n")
    except OSError:
        pass
    r.close()
    # a well-formed client is still served, promptly
    r = Raw(server.port, timeout=5)
    assert r.hello(cid="good").startswith(b"OK ")
    seq = int.from_bytes(os.urandom(6), "big")
    r.send(b"EV good %d 0.0\n" % seq)
    assert r.line() == b"ACK good %d\n" % seq
    r.close()


# --- reconnect, offline buffering, client restarts ------------------------------------------
def test_client_buffers_while_server_down_and_resends(tmp_path):
    db = tmp_path / "events.db"
    ob = tmp_path / "outbox.db"
    with socket.socket() as s:  # pick a free port for both server runs
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    c = EventClient("127.0.0.1", port, "cam", TOKEN, outbox=ob, backoff_initial=0.05, backoff_max=0.2)
    t_down = time.time()
    for _ in range(5):
        c.submit("cam", t_down)
    assert not c.flush(0.5)
    c.close(timeout=0.1)  # the client process "restarts": pending events stay in the outbox
    c = EventClient("127.0.0.1", port, "cam", TOKEN, outbox=ob, backoff_initial=0.05, backoff_max=0.2)
    assert c.pending == 5
    assert c.submit("cam", time.time()) == 5  # the sequence continues
    time.sleep(0.6)  # detections aged while the server was away
    with ServerThread(db, TOKEN, port=port):
        assert c.flush(10)
        c.close()
    rows = _events(db)
    assert [q for _, q, *_ in rows] == [0, 1, 2, 3, 4, 5]
    assert abs(rows[0][2] - t_down) < 0.5  # the age kept the detection time right


SERVER_CMD = [sys.executable, "-m", "sensorcal_jax.acquisition.server", "serve"]


def _start_server_process(db, port):
    env = dict(os.environ, SENSORCAL_TOKEN=TOKEN)
    p = subprocess.Popen(
        SERVER_CMD + ["--db", str(db), "--port", str(port)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    line = p.stdout.readline()
    assert line.startswith("listening on 127.0.0.1:"), line
    return p, int(line.split()[2].rsplit(":", 1)[1])


def test_sigkill_mid_load_loses_no_acknowledged_event(tmp_path):
    db = tmp_path / "events.db"
    p, port = _start_server_process(db, 0)
    n_clients, n_ev = 8, 400
    clients = [
        EventClient(
            "127.0.0.1",
            port,
            f"s{i}",
            TOKEN,
            outbox=tmp_path / f"ob{i}.db",
            window=32,
            backoff_initial=0.05,
            backoff_max=0.3,
            record_latency=True,
        )
        for i in range(n_clients)
    ]

    def work(c):
        for _ in range(n_ev):
            c.submit(c.client_id, time.time())
            time.sleep(0.0005)

    ths = [threading.Thread(target=work, args=(c,)) for c in clients]
    for t in ths:
        t.start()
    while sum(c.stats["acked"] for c in clients) < n_clients * n_ev // 3:
        time.sleep(0.01)
    p.send_signal(signal.SIGKILL)
    p.wait()
    acked_before = set().union(*[set(c.acked_keys) for c in clients])
    assert 0 < len(acked_before) < n_clients * n_ev
    p2, _ = _start_server_process(db, port)
    try:
        for t in ths:
            t.join()
        for c in clients:
            assert c.flush(60), c.stats
            c.close()
    finally:
        p2.send_signal(signal.SIGTERM)
        p2.wait(20)
    rows = _events(db)
    keys = [(s, q) for s, q, *_ in rows]
    assert len(keys) == len(set(keys)) == n_clients * n_ev
    assert acked_before <= set(keys)
    # every client lost its connection and came back (how many events were in flight at
    # the kill is up to the scheduler; test_resend_after_disconnect counts them exactly)
    assert all(c.stats["reconnects"] >= 1 for c in clients), [c.stats for c in clients]


def test_resend_after_disconnect_is_exactly_the_unacknowledged(tmp_path):
    """A peer that acknowledges 4 of 10 events and hangs up: the client resends exactly the 6."""
    listener = socket.socket()
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    port = listener.getsockname()[1]
    seen = []

    def peer():
        conn, _ = listener.accept()
        f = conn.makefile("rb")
        assert f.readline().startswith(b"HELLO cam ")
        conn.sendall(b"OK 0.0 1\n")
        while len(seen) < 10:
            seen.append(f.readline().split()[:3])
        conn.sendall(b"".join(b"ACK %s %s\n" % (s_, q) for _, s_, q in seen[:4]))
        time.sleep(0.2)
        conn.close()
        listener.close()

    th = threading.Thread(target=peer, daemon=True)
    th.start()
    c = EventClient(
        "127.0.0.1", port, "cam", TOKEN, outbox=tmp_path / "ob.db", window=64, backoff_initial=0.05, backoff_max=0.2
    )
    for _ in range(10):
        c.submit("cam", time.time())
    th.join(10)
    assert not th.is_alive()
    assert [q for *_, q in seen] == [b"%d" % k for k in range(10)]
    assert c.stats["acked"] == 4 and c.pending == 6
    with ServerThread(tmp_path / "events.db", TOKEN, port=port) as srv:
        assert c.flush(10), c.stats
        c.close()
        st_ = srv.server.storage_stats
        assert (st_["stored"], st_["duplicates"]) == (6, 0)
    assert c.stats["resent"] == 6 and c.stats["reconnects"] == 1 and c.stats["sent"] == 16
    assert [q for _, q, *_ in _events(tmp_path / "events.db")] == [4, 5, 6, 7, 8, 9]


# --- the command line -------------------------------------------------------------------------
def test_cli_status_export_tail(server, tmp_path):
    c = EventClient("127.0.0.1", server.port, "cam-x", TOKEN)
    base = time.time() - 10  # detections in the past (a future time would be clamped to receipt)
    for k in range(3):
        c.submit("cam-x", base + k)
    c.submit("cam-y", base + 0.5)
    assert c.flush(10)
    db = str(server.server.db_path)
    run = lambda *a: subprocess.run(
        [sys.executable, "-m", "sensorcal_jax.acquisition.server", *a], capture_output=True, text=True, timeout=60
    )
    out = run("status", "--db", db)
    assert out.returncode == 0, out.stderr
    assert "server: running" in out.stdout and "cam-x" in out.stdout and "connected" in out.stdout
    out = run("export", "--db", db, "--out", str(tmp_path / "events.csv"))
    assert out.returncode == 0 and "wrote 4 events" in out.stdout
    lines = (tmp_path / "events.csv").read_text().splitlines()
    assert lines[0] == "time,sensor"
    assert [l.split(",")[1] for l in lines[1:]] == ["cam-x", "cam-y", "cam-x", "cam-x"]
    ts = [float(l.split(",")[0]) for l in lines[1:]]
    assert ts == sorted(ts)
    out = run("tail", "--db", db, "-n", "2")
    assert out.returncode == 0 and len(out.stdout.splitlines()) == 2
    c.close()
    out = run("status", "--db", str(tmp_path / "nope.db"))
    assert out.returncode == 2 and "does not exist" in out.stderr
    assert export_csv(db, tmp_path / "e2.csv", since=base + 1.5) == 1
    for sub in ("serve", "status", "export", "tail"):
        out = run(sub, "--help")
        assert out.returncode == 0 and "--db" in out.stdout


def test_not_a_database(tmp_path):
    bad = tmp_path / "bad.db"
    bad.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(ValueError, match="not an event database"):
        status_report(bad)
    st_ = ServerThread(bad, TOKEN, port=0)
    with pytest.raises(ValueError, match="not an event database"):
        st_.start()


def test_acquisition_imports_no_jax():
    code = (
        "import sys\n"
        "import sensorcal_jax.acquisition.events_format, sensorcal_jax.acquisition.cmdline\n"
        "import sensorcal_jax.acquisition.server, sensorcal_jax.acquisition.client\n"
        "import sensorcal_jax.acquisition.serial\n"
        "assert 'numpy' not in sys.modules, 'numpy imported'  # the standard library (and pyserial) only\n"
        "import sensorcal_jax.acquisition.camera\n"
        "bad = [m for m in sys.modules if m == 'jax' or m.startswith(('jax.', 'jaxlib'))]\n"
        "assert not bad, bad\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
