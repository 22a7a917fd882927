"""The acquisition command lines as real processes: one token rule, one address rule,
one-line errors (exit 2), sinks and clean shutdown on SIGINT/SIGTERM, against a real
server process on loopback and real files."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_acquisition_serial import feed_until, serial_process, stop_with
from test_acquisition_server import _events

from sensorcal_jax.acquisition.serial import encode_frame
from sensorcal_jax.io.events import load_events

TOKEN = "cli-token-0123"
REPO = Path(__file__).resolve().parents[1]
PROGRAMS = {
    "server": ["sensorcal_jax.acquisition.server", "serve"],
    "client": ["sensorcal_jax.acquisition.client"],
    "serial": ["sensorcal_jax.acquisition.serial"],
    "camera": ["sensorcal_jax.acquisition.camera"],
}


def _env(**extra):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("SENSORCAL_TOKEN", None)
    env.update(extra)
    return env


def _cmd(prog, *args):
    return [sys.executable, "-m", *PROGRAMS[prog], *args]


def _start(cmd, stderr=subprocess.PIPE):
    """A program of ``_cmd`` started in the background, text stdout piped."""
    return subprocess.Popen(cmd, env=_env(), cwd=REPO, stdout=subprocess.PIPE, stderr=stderr, text=True)


def _run(prog, *args, env=None, timeout=60):
    return subprocess.run(
        _cmd(prog, *args), capture_output=True, text=True, timeout=timeout, cwd=REPO, env=env or _env()
    )


def _one_error_line(out, *words):
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), out.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])


def _program_args(prog, tmp_path, *sink):
    """The arguments that get each program as far as reading its token."""
    if prog == "server":
        return ["--db", str(tmp_path / "s.db"), "--port", "0"]
    if prog == "client":
        f = tmp_path / "e.csv"
        f.write_text("time,sensor\n1.5,cam-1\n")
        return [str(f), *sink]
    if prog == "serial":
        return ["loop://", *sink]
    return [str(tmp_path / "v.avi"), "--sensor", "cam-1", *sink]


# --- errors: one line, exit 2 ----------------------------------------------------------------
@pytest.mark.parametrize("prog", ["client", "serial", "camera"])
@pytest.mark.parametrize("address", ["localhost", "localhost:0", "localhost:70000", ":5050", "host:port"])
def test_bad_server_address_is_one_error_line(tmp_path, prog, address):
    out = _run(prog, *_program_args(prog, tmp_path, "--server", address, "--token", TOKEN))
    _one_error_line(out, "--server", "HOST:PORT", repr(address))


@pytest.mark.parametrize("prog", ["server", "client", "serial", "camera"])
@pytest.mark.parametrize(
    "content, words",
    [(None, ["does not exist"]), ("\n", ["is empty"]), ("two words\n", ["printable"]), ("dir", ["cannot be read"])],
)
def test_bad_token_file_is_one_error_line(tmp_path, prog, content, words):
    tok = tmp_path / "tok"
    if content == "dir":
        tok.mkdir()
    elif content is not None:
        tok.write_text(content)
    out = _run(prog, *_program_args(prog, tmp_path, "--server", "127.0.0.1:9"), "--token-file", str(tok))
    _one_error_line(out, str(tok), *words)
    assert not (tmp_path / "s.db.token").exists()  # the server did not fall back to <db>.token


@pytest.mark.parametrize("prog", ["server", "client", "serial", "camera"])
def test_token_and_token_file_together_is_an_error(tmp_path, prog):
    (tmp_path / "tok").write_text(TOKEN)
    out = _run(
        prog,
        *_program_args(prog, tmp_path, "--server", "127.0.0.1:9"),
        "--token",
        TOKEN,
        "--token-file",
        str(tmp_path / "tok"),
    )
    _one_error_line(out, "--token")


@pytest.mark.parametrize("prog", ["client", "serial", "camera"])
def test_no_token_at_all_is_an_error(tmp_path, prog):
    out = _run(prog, *_program_args(prog, tmp_path, "--server", "127.0.0.1:9"))
    _one_error_line(out, "no token", "--token-file", "$SENSORCAL_TOKEN")


def test_camera_needs_a_sink_and_client_a_valid_events_file(tmp_path):
    _one_error_line(_run("camera", "v.avi", "--sensor", "c1"), "--server", "--events-csv")
    (tmp_path / "bad.csv").write_text("time,sensor\nsoon,cam\n")
    out = _run("client", str(tmp_path / "bad.csv"), "--server", "127.0.0.1:9", "--token", TOKEN)
    _one_error_line(out, "line 2", "'soon' is not a number")


# --- against a real server process ----------------------------------------------------------
@contextlib.contextmanager
def server_process(tmp_path):
    """``server serve`` on a free port, its token from a file; yields (port, db path, process)."""
    (tmp_path / "server.token").write_text(TOKEN + "\n")
    db = tmp_path / "events.db"
    p = _start(
        _cmd("server", "--db", str(db), "--port", "0", "--token-file", str(tmp_path / "server.token")),
        stderr=subprocess.DEVNULL,
    )
    try:
        line = p.stdout.readline()
        assert line.startswith("listening on 127.0.0.1:"), line
        yield int(line.split()[2].rsplit(":", 1)[1]), db, p
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)


@pytest.fixture
def server(tmp_path):
    with server_process(tmp_path) as s:
        yield s


def _rows(db):
    return [(s_, q, t, c) for s_, q, t, _, c in _events(db)]


def test_client_sends_an_events_file_token_precedence(server, tmp_path):
    port, db, _ = server
    now = time.time()
    events = tmp_path / "offline.csv"
    events.write_text("time,sensor\n" + "".join(f"{now - 30 + k!r},cam-{k % 3}\n" for k in range(12)))
    (tmp_path / "good").write_text(TOKEN + "\n")
    # a wrong $SENSORCAL_TOKEN loses against --token-file ...
    out = _run(
        "client",
        str(events),
        "--server",
        f"127.0.0.1:{port}",
        "--token-file",
        str(tmp_path / "good"),
        "--client-id",
        "uploader",
        "--outbox",
        str(tmp_path / "up.outbox"),
        env=_env(SENSORCAL_TOKEN="wrong-token"),
    )
    assert out.returncode == 0, out.stderr
    assert out.stderr == f"{events}: 12 events; stored 12, refused 0, pending 0 (server 127.0.0.1:{port})\n"
    rows = _rows(db)
    assert sorted((s, q) for s, q, _, _ in rows) == sorted((f"cam-{k}", q) for k in range(3) for q in range(4))
    assert {c for *_, c in rows} == {"uploader"}
    for (_s, _q, t, _), k in zip(sorted(rows, key=lambda r: r[2]), range(12)):
        assert abs(t - (now - 30 + k)) < 1.0  # server time = receipt - age
    # ... and is used when it is the only source; a wrong one is refused by the server: one error line
    out = _run("client", str(events), "--server", f"127.0.0.1:{port}", env=_env(SENSORCAL_TOKEN="wrong-token"))
    _one_error_line(out, "wrong token", "12 events not acknowledged")
    assert len(_rows(db)) == 12


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_serial_to_server_and_csv_then_clean_shutdown(server, tmp_path, sig):
    port, db, srv = server
    csv_path = tmp_path / "base.csv"
    frames = b"".join(encode_frame(n, 3, 100 * n) for n in (1, 2, 3))
    with serial_process(
        "--server",
        f"127.0.0.1:{port}",
        "--events-csv",
        str(csv_path),
        "--outbox",
        str(tmp_path / "base.outbox"),
        "--stats-interval",
        "0",
        env=_env(SENSORCAL_TOKEN=TOKEN),
    ) as (proc, master):
        assert feed_until(proc, master, frames, lambda: len(_rows(db)) == 3)
        err = stop_with(proc, sig, within=8)
    assert proc.returncode == 0, err
    assert "serial reader stats:" in err and "submitted=3" in err
    assert sorted((s, c) for s, _, _, c in _rows(db)) == [(f"mote-{n}", "basestation") for n in (1, 2, 3)]
    ev = load_events(csv_path)  # the tee wrote the same events to the CSV
    assert sorted(ev.sensor_labels()) == ["mote-1", "mote-2", "mote-3"]
    # tail --follow prints the events as time,sensor,seq,client rows and stops cleanly on the signal
    tail = _start(
        [sys.executable, "-m", "sensorcal_jax.acquisition.server", "tail", "--db", str(db), "-f", "--interval", "0.1"]
    )
    try:
        got = [tail.stdout.readline().strip().split(",") for _ in range(3)]
        err = stop_with(tail, sig, within=5)
    finally:
        if tail.poll() is None:
            tail.kill()
    assert tail.returncode == 0 and err == ""
    assert sorted((s_, q, c) for _, s_, q, c in got) == [(f"mote-{n}", "0", "basestation") for n in (1, 2, 3)]
    assert sorted(float(t) for t, *_ in got) == sorted(t for _, _, t, _ in _rows(db))  # the stored doubles
    # the server shuts down cleanly on a signal too, and reports what it stored
    srv.send_signal(sig)
    out, _ = srv.communicate(timeout=30)
    assert srv.returncode == 0
    stats = json.loads(out.strip().splitlines()[-1])
    assert stats["storage"]["stored"] == 3 and stats["server"]["rejected"] == 0


def test_camera_sigterm_stops_a_live_source_cleanly(tmp_path):
    from test_acquisition_camera import crossings_video

    video = crossings_video(tmp_path / "cam.avi", [3.0], duration=5.0)
    # a file played as a live source (--live): reopened at its end, so it runs until stopped
    proc = _start(_cmd("camera", str(video), "--sensor", "cam-1", "--events-csv", str(tmp_path / "e.csv"), "--live"))
    try:
        t_end = time.monotonic() + 30
        while not (tmp_path / "e.csv").exists() and time.monotonic() < t_end:
            time.sleep(0.1)
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "cam-1:" in err and "(stop_event)" in err
    assert (tmp_path / "e.csv").read_text().splitlines()[0] == "time,sensor"
