"""Issue 29 point 2: the acquisition programs say what happened.  The client counts stored, refused (with the
server's reason) and pending events and exits non-zero when any was refused; the server's ``status`` counts
the refusals; a wrong token, a dead server, a missing serial device and a busy port each end at once in one
``error:`` line, with nothing accepted lost and nothing left behind.  Real server processes on loopback,
real SQLite files, real pseudo-terminals."""

from __future__ import annotations

import json
import logging
import os
import socket
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
from test_acquisition_cli import TOKEN, _cmd, _env, _one_error_line, _rows, _run, server_process
from test_acquisition_serial import _new_pty, _wait_for, feed_until, serial_process

from sensorcal_jax.acquisition.client import EventClient
from sensorcal_jax.acquisition.serial import PortUnavailable, SerialReader, encode_frame
from sensorcal_jax.acquisition.server import ServerThread
from sensorcal_jax.acquisition.sink import ListSink
from sensorcal_jax.acquisition.store import EventStore, status_report
from sensorcal_jax.io.events import events_from_arrays, save_events
from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic

REFUSED = "exceeds the limit of 604800 s (the server's --max-age)"


@pytest.fixture
def server(tmp_path):
    with server_process(tmp_path) as s:
        yield s


def _free_port() -> int:
    """A port nothing listens on (bound, read, closed)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _outbox_rows(path) -> int:
    con = sqlite3.connect(path)
    try:
        return con.execute("SELECT count(*) FROM outbox").fetchone()[0]
    finally:
        con.close()


def _simulated_events_file(path, n=600):
    """The Ch.3 simulator's events, written as they come: times from 0 s, i.e. 1970 on the epoch."""
    pos = np.array([[0, 0], [30, 0], [30, 30], [0, 30]], float)
    tr = simulate_traffic(graph_from_undirected(pos, [(0, 1), (1, 2), (2, 3), (3, 0)]), 2, n, rng=3)
    save_events(path, events_from_arrays(tr.times, [f"cam-{v}" for v in tr.sensor]))
    return path


def _status(db, *args) -> str:
    out = subprocess.run(
        [sys.executable, "-m", "sensorcal_jax.acquisition.server", "status", "--db", str(db), *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=_env(),
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def _send(port, *args, env=None):
    return _run("client", *args, "--server", f"127.0.0.1:{port}", env=env or _env(SENSORCAL_TOKEN=TOKEN))


# --- refused events: counted, with the server's reason, on both sides -------------------------------------
def test_refused_events_are_counted_apart_with_the_reason_and_status_counts_them(server, tmp_path):
    port, db, _ = server
    sim = _simulated_events_file(tmp_path / "sim.csv")
    out = _send(port, str(sim), "--outbox", str(tmp_path / "ob.db"))
    assert out.returncode == 1, out.stderr
    lines = out.stderr.strip().splitlines()
    assert f"{sim}: 600 events; stored 0, refused 600, pending 0 (server 127.0.0.1:{port})" in lines
    (why,) = [line for line in lines if line.startswith("  refused 600: ")]
    assert REFUSED in why and "(event times 1970-01-01 00:00:" in why
    assert len(lines) == 3  # one warning for the reason, the summary, the reason's line: not 600 warnings
    assert _outbox_rows(tmp_path / "ob.db") == 0  # a resend would be refused again
    # a file with both: each counted where it belongs
    now = time.time()
    mixed = tmp_path / "mixed.csv"
    mixed.write_text("time,sensor\n" + "".join(f"{now - 10 + k!r},cam-1\n" for k in range(5)) + "3.5,cam-2\n" * 3)
    out = _send(port, str(mixed), "--client-id", "mixed")
    assert out.returncode == 1 and "8 events; stored 5, refused 3, pending 0" in out.stderr, out.stderr
    assert sorted(s for s, *_ in _rows(db)) == ["cam-1"] * 5
    # the server's status: refusals per client, with the last reason
    rep = json.loads(_status(db, "--json"))
    per = {c["client_id"]: c for c in rep["clients"]}
    assert rep["n_events"] == 5 and rep["n_refused"] == 603
    assert (per["replay"]["n_refused"], per["replay"]["n_events"], per["mixed"]["n_refused"]) == (600, 0, 3)
    assert REFUSED in per["mixed"]["last_refusal"] and per["replay"]["n_rejected"] == 0
    text = _status(db)
    assert "events: 5 stored, 603 refused (not stored)" in text
    rows = [line.split()[:7] for line in text.splitlines()]
    assert ["replay", "offline", "events", "0", "refused", "600", "rejected"] in rows


def test_refusals_do_not_close_the_connection_and_reach_the_final_stats(tmp_path):
    """600 refused events on one connection: not 'bad lines' (no too-many-errors close and reconnect)."""
    with ServerThread(tmp_path / "e.db", TOKEN, port=0, max_errors=3) as srv:
        c = EventClient("127.0.0.1", srv.port, "cam", TOKEN, backoff_max=0.2)
        for k in range(600):
            c.submit("cam", 1.0 + k)
        c.submit("cam", time.time() - 1.0)
        assert c.flush(30), c.stats
        c.close()
        assert (c.stats["acked"], c.stats["refused"], c.stats["reconnects"]) == (1, 600, 0)
        assert srv.server.stats["events_refused"] == 600 and srv.server.stats["closed_errors"] == 0
    (r,) = c.refusals.values()
    assert r["n"] == 600 and (r["t_min"], r["t_max"]) == (1.0, 600.0) and REFUSED in r["example"]


# --- a wrong token: one error line at the first refusal -----------------------------------------------------
def test_wrong_token_is_one_error_line_at_the_first_refusal(server, tmp_path):
    port, db, _ = server
    f = tmp_path / "e.csv"
    f.write_text("time,sensor\n" + "".join(f"{time.time() - 5 + k!r},cam-1\n" for k in range(4)))
    t = time.monotonic()
    out = _send(port, str(f), "--outbox", str(tmp_path / "ob.db"), env=_env(SENSORCAL_TOKEN="wrong-token"))
    took = time.monotonic() - t
    _one_error_line(out, f"server 127.0.0.1:{port} rejected client 'replay': wrong token", "4 events")
    assert f"kept in the outbox {tmp_path / 'ob.db'}" in out.stderr and "None" not in out.stderr
    assert took < 15  # not the 60 s of --timeout, retrying
    assert _outbox_rows(tmp_path / "ob.db") == 4 and _rows(db) == []
    out = _send(port, str(f), env=_env(SENSORCAL_TOKEN="wrong-token"))  # no outbox: said so, not "None"
    _one_error_line(out, "wrong token", "4 events not acknowledged, not kept (no outbox file)")
    # the library: one attempt, then the error is kept and flush returns at once
    with ServerThread(tmp_path / "s.db", TOKEN, port=0) as srv:
        c = EventClient("127.0.0.1", srv.port, "intruder", "not-it", backoff_initial=0.01, backoff_max=0.02)
        c.submit("intruder", time.time())
        assert _wait_for(lambda: c.error is not None, timeout=2.0)
        t = time.monotonic()
        assert not c.flush(10) and time.monotonic() - t < 1.0
        time.sleep(0.5)  # (a retry loop would have connected ~25 more times by now)
        assert srv.server.stats["connections"] == 1 and srv.server.stats["rejected"] == 1
        c.close(timeout=0.1)
    assert "wrong token" in str(c.error) and c.stats["auth_failed"]


# --- a dead server: connection refused at once, the events kept ----------------------------------------------
def test_dead_server_says_connection_refused_at_once_and_keeps_the_events(tmp_path, caplog):
    port = _free_port()
    t0 = time.monotonic()
    c = EventClient("127.0.0.1", port, "cam", TOKEN, outbox=tmp_path / "lib.db", wait_for_server=False)
    for _ in range(3):
        c.submit("cam", time.time())
    assert _wait_for(lambda: c.error is not None, timeout=2.0) and time.monotonic() - t0 < 2.0
    assert f"127.0.0.1:{port}: connection refused" in str(c.error)
    c.close(timeout=0.1)
    assert _outbox_rows(tmp_path / "lib.db") == 3
    # the default (the camera and serial programs: offline operation) waits, and says why at once
    caplog.set_level(logging.WARNING, logger="sensorcal_jax.acquisition.client")
    caplog.clear()
    c = EventClient("127.0.0.1", port, "cam", TOKEN, outbox=tmp_path / "cam.db", backoff_initial=0.05)
    c.submit("cam", time.time())
    assert _wait_for(lambda: "connection refused" in caplog.text, timeout=2.0)
    time.sleep(0.5)  # retrying: said once, not once a try
    (msg,) = [r.getMessage() for r in caplog.records]
    assert msg.endswith(f"connection refused; events wait in the outbox {tmp_path / 'cam.db'}, retrying")
    assert c.error is None
    c.close(timeout=0.1)
    # the program: one error line, every row of the file in the outbox
    now = time.time()
    f = tmp_path / "e.csv"
    f.write_text("time,sensor\n" + "".join(f"{now - 20 + k!r},cam-{k % 2}\n" for k in range(10)))
    ob = tmp_path / "ob.db"
    t = time.monotonic()
    out = _send(port, str(f), "--outbox", str(ob))
    assert time.monotonic() - t < 15
    _one_error_line(
        out, f"127.0.0.1:{port}: connection refused", f"10 events not acknowledged, kept in the outbox {ob}"
    )
    assert _outbox_rows(ob) == 10
    # ... which a later run sends alone, once the server is there
    with ServerThread(tmp_path / "events.db", TOKEN, port=port) as srv:
        out = _send(port, "--outbox", str(ob))
        assert out.returncode == 0, out.stderr
        assert (
            f"outbox {ob}: 10 events (10 from the outbox's earlier run); stored 10, refused 0, pending 0" in out.stderr
        )
        assert srv.server.storage_stats["stored"] == 10
    assert _outbox_rows(ob) == 0
    con = sqlite3.connect(tmp_path / "events.db")
    t_stored = sorted(t for (t,) in con.execute("SELECT t FROM events"))
    con.close()
    assert np.allclose(t_stored, [now - 20 + k for k in range(10)], atol=1.0)  # the detection times, kept


def test_wait_for_server_retries_until_it_comes(tmp_path):
    port = _free_port()
    f = tmp_path / "e.csv"
    f.write_text("time,sensor\n" + "".join(f"{time.time() - 5 + k!r},cam-1\n" for k in range(3)))
    proc = subprocess.Popen(
        _cmd("client", str(f), "--server", f"127.0.0.1:{port}", "--wait-for-server", "--timeout", "30"),
        env=_env(SENSORCAL_TOKEN=TOKEN),
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(1.5)
    waiting = proc.poll() is None  # (no server yet: still there, retrying)
    with ServerThread(tmp_path / "events.db", TOKEN, port=port):
        try:
            _, err = proc.communicate(timeout=40)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise
    assert waiting and proc.returncode == 0, err
    assert "connection refused" in err and "3 events; stored 3, refused 0, pending 0" in err


# --- a missing serial device: an error after a bounded number of tries ------------------------------------------
def test_missing_serial_device_is_an_error_after_bounded_retries(tmp_path):
    r = SerialReader(str(tmp_path / "ttyNONE"), sink=ListSink(), reopen_initial=0.05, reopen_max=0.1, open_retries=2)
    with pytest.raises(PortUnavailable, match=r"ttyNONE did not open in 3 attempts over .* No such file"):
        r.run()
    assert r.stats.reopen_attempts == 3 and r.stats.opens == 0
    with pytest.raises(ValueError, match="open_retries"):
        SerialReader("loop://", sink=ListSink(), open_retries=-1)
    t = time.monotonic()
    out = _run("serial", str(tmp_path / "ttyUSB0"), "--events-csv", str(tmp_path / "e.csv"))  # the default: 3
    assert 3.0 < time.monotonic() - t < 20
    err = out.stderr.strip().splitlines()
    assert out.returncode == 2 and err[-1].startswith("error: serial port "), out.stderr
    assert "ttyUSB0 did not open in 4 attempts" in err[-1] and "--wait-for-device waits for it" in err[-1]
    out = _run("serial", str(tmp_path / "ttyUSB0"), "--open-retries", "0", "--events-csv", str(tmp_path / "e.csv"))
    assert out.returncode == 2 and "did not open in 1 attempt over" in out.stderr


def test_wait_for_device_waits_for_a_device_plugged_in_later(tmp_path):
    link = tmp_path / "ttyMOTE"  # the udev name, there once the device is plugged in
    csv_path = tmp_path / "e.csv"
    args = [str(link), "--wait-for-device", "--reopen-max", "0.5", "--events-csv", str(csv_path)]
    proc = subprocess.Popen(
        _cmd("serial", *args, "--max-events", "2", "--duration", "40", "--stats-interval", "0"),
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    master = slave = None
    try:
        time.sleep(2.5)  # 0.5 s retries: three would be over long before this
        assert proc.poll() is None
        master, slave, name = _new_pty()
        os.symlink(name, link)
        frames = encode_frame(1, 0, 1) + encode_frame(2, 0, 2)
        feed_until(proc, master, frames, lambda: proc.poll() is not None)
        _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        for fd in (master, slave):
            if fd is not None:
                os.close(fd)
    assert proc.returncode == 0, err
    assert sorted(r.split(",")[1] for r in csv_path.read_text().splitlines()[1:]) == ["mote-1", "mote-2"]


def test_serial_with_a_wrong_token_stops_with_the_error(server, tmp_path):
    port, db, _ = server
    with serial_process(
        "--server", f"127.0.0.1:{port}", "--outbox", str(tmp_path / "b.db"), env=_env(SENSORCAL_TOKEN="wrong")
    ) as (proc, _master):
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 2, err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"error: server 127.0.0.1:{port} rejected client 'basestation': wrong token"), err
    assert _rows(db) == []


# --- a server that cannot start: says why, leaves nothing -------------------------------------------------------
def test_server_that_cannot_start_leaves_nothing_behind(tmp_path):
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    port = busy.getsockname()[1]
    try:
        out = _run("server", "--db", str(tmp_path / "busy.db"), "--port", str(port))  # no token: <db>.token
    finally:
        busy.close()
    _one_error_line(out, f"cannot listen on 127.0.0.1:{port}: address already in use", "--port")
    assert "created a new token" not in out.stderr
    assert sorted(os.listdir(tmp_path)) == []  # no .db, .db-wal, .lock, .token
    # a database that cannot be opened: no lock file or journal beside it either
    bad = tmp_path / "bad.db"
    bad.write_bytes(b"not sqlite" * 100)
    with pytest.raises(ValueError, match="not an event database"):
        ServerThread(bad, TOKEN, port=0).start()
    assert sorted(os.listdir(tmp_path)) == ["bad.db"] and bad.read_bytes() == b"not sqlite" * 100
    # and a server that starts writes its new token once it listens
    p = subprocess.Popen(
        _cmd("server", "--db", str(tmp_path / "ok.db"), "--port", "0"),
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert p.stdout.readline().startswith("listening on 127.0.0.1:")
        assert (tmp_path / "ok.db.token").exists()
    finally:
        p.terminate()
        p.communicate(timeout=20)
    assert p.returncode == 0


def test_a_database_from_before_the_refusal_counts(tmp_path):
    """The schema of a file written before n_refused and last_refusal existed (version 1 as it was)."""
    db = tmp_path / "old.db"
    con = sqlite3.connect(db)
    con.executescript(
        "CREATE TABLE events(id INTEGER PRIMARY KEY, sensor TEXT NOT NULL, seq INTEGER NOT NULL, t REAL NOT NULL,"
        " t_recv REAL NOT NULL, client TEXT NOT NULL, UNIQUE(sensor, seq));"
        "CREATE TABLE clients(client_id TEXT PRIMARY KEY, peer TEXT, connected INTEGER NOT NULL DEFAULT 0,"
        " first_seen REAL, last_seen REAL, n_events INTEGER NOT NULL DEFAULT 0,"
        " n_rejected INTEGER NOT NULL DEFAULT 0);"
        "CREATE TABLE snapshots(sensor TEXT NOT NULL, seq INTEGER NOT NULL, path TEXT NOT NULL,"
        " t_recv REAL NOT NULL, PRIMARY KEY(sensor, seq));"
        "CREATE TABLE server(key TEXT PRIMARY KEY, value TEXT);"
        "INSERT INTO clients(client_id, peer, n_events) VALUES ('cam', 'x', 2);"
        "PRAGMA user_version=1;"
    )
    con.close()
    rep = status_report(db)  # read-only: the columns are not there yet
    assert rep["n_refused"] == 0 and rep["clients"][0]["n_refused"] == 0
    store = EventStore(db)
    store.count_refused({"cam": (4, "bad-field age '9e9' exceeds the limit")})
    store.close()
    c = status_report(db)["clients"][0]
    assert (c["n_events"], c["n_refused"], c["last_refusal"]) == (2, 4, "bad-field age '9e9' exceeds the limit")
