"""Load and fault benchmark of the acquisition stack (issue: hardware acquisition).

    python -m experiments.bench_acquisition [--clients 50] [--events 2000] [--out DIR]

1. load:  a real server process on loopback, ``--clients`` EventClients (each with
   its own on-disk outbox) submitting ``--events`` events each, concurrently;
   counts lost and duplicated events in the server's database and reports events
   per second and the p50/p99 acknowledgement latency (send -> ACK) at saturation;
   "paced": the same clients at 20 events/s each, for the latency a deployment sees.
2. crash: the same load, the server killed with SIGKILL once a third of the events
   are acknowledged, restarted on the same database and port; checks that every
   event acknowledged before the kill is stored, and that the clients' resends
   fill the rest with no duplicates.
3. fuzz:  hypothesis-generated random byte streams at the live server and at the
   serial decoders: no crash, no hang, well-formed events still accepted.
4. camera: 640x480 frames per second of the motion detector on one core
   (``experiments/bench_camera.py``: the detector alone, and the whole loop on a video file).

Prints a table and writes ``bench_acquisition.json`` in DIR.
"""

from __future__ import annotations

import json
import os
import platform
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from experiments._scripts import script_parser
from sensorcal_jax.acquisition.client import EventClient

TOKEN = "bench-token"


def _server(db, port=0):
    env = dict(os.environ, SENSORCAL_TOKEN=TOKEN)
    p = subprocess.Popen(
        [sys.executable, "-m", "sensorcal_jax.acquisition.server", "serve", "--db", str(db), "--port", str(port)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    line = p.stdout.readline()
    if not line.startswith("listening on"):
        p.kill()
        raise RuntimeError(f"server did not start: {line!r}")
    return p, int(line.split()[2].rsplit(":", 1)[1])


def _db_check(db, n_clients, n_events):
    con = sqlite3.connect(db)
    rows = con.execute("SELECT sensor, seq FROM events").fetchall()
    con.close()
    keys = set(rows)
    expected = {(f"s{i:02d}", q) for i in range(n_clients) for q in range(n_events)}
    return dict(
        stored=len(rows),
        distinct=len(keys),
        lost=len(expected - keys),
        duplicated=len(rows) - len(keys),
        unexpected=len(keys - expected),
    ), keys


def _clients(tmp, port, n_clients, tag):
    return [
        EventClient(
            "127.0.0.1",
            port,
            f"s{i:02d}",
            TOKEN,
            outbox=os.path.join(tmp, f"{tag}_ob{i}.db"),
            window=64,
            backoff_initial=0.05,
            backoff_max=0.5,
            record_latency=True,
        )
        for i in range(n_clients)
    ]


def _submit_all(clients, n_events, rate_hz=None):
    """One thread per client submitting ``n_events``: as fast as it can, or paced at ``rate_hz``
    (clients phase-shifted evenly).  Returns the started threads."""

    def work(c, phase):
        time.sleep(phase)
        t_next = time.perf_counter()
        for _ in range(n_events):
            c.submit(c.client_id, time.time())
            if rate_hz is not None:
                t_next += 1.0 / rate_hz
                time.sleep(max(0.0, t_next - time.perf_counter()))

    phase = (lambda k: 0.0) if rate_hz is None else (lambda k: k / (len(clients) * rate_hz))
    ths = [threading.Thread(target=work, args=(c, phase(k))) for k, c in enumerate(clients)]
    for t in ths:
        t.start()
    return ths


def _run_clients(tmp, tag, n_clients, n_events, rate_hz=None, flush_s=600):
    """A server process and ``n_clients`` clients submitting ``n_events`` each; the database checked after."""
    db = os.path.join(tmp, f"{tag}.db")
    p, port = _server(db)
    try:
        clients = _clients(tmp, port, n_clients, tag)
        t0 = time.perf_counter()
        for t in _submit_all(clients, n_events, rate_hz):
            t.join()
        ok = all(c.flush(flush_s) for c in clients)
        wall = time.perf_counter() - t0
        lat = np.concatenate([np.asarray(c.latencies) for c in clients])
        for c in clients:
            c.close()
    finally:
        p.send_signal(signal.SIGTERM)
        p.wait(30)
    chk, _ = _db_check(db, n_clients, n_events)
    return dict(
        clients=n_clients,
        events_per_client=n_events,
        all_flushed=ok,
        wall_s=wall,
        ack_latency_p50_ms=float(np.percentile(lat, 50) * 1e3),
        ack_latency_p99_ms=float(np.percentile(lat, 99) * 1e3),
        **chk,
        passed=bool(ok and chk["lost"] == 0 and chk["duplicated"] == 0 and chk["unexpected"] == 0),
    )


def bench_load(tmp, n_clients, n_events):
    r = _run_clients(tmp, "load", n_clients, n_events)
    r["events_per_s"] = n_clients * n_events / r["wall_s"]
    return r


def bench_paced(tmp, n_clients, n_events, rate_hz):
    """Latency at a sensor-like rate: each client submits ``rate_hz`` events per second."""
    r = _run_clients(tmp, "paced", n_clients, n_events, rate_hz=rate_hz, flush_s=120)
    r["rate_hz_per_client"] = rate_hz
    return r


def bench_crash(tmp, n_clients, n_events, kill_fraction=1 / 3):
    db = os.path.join(tmp, "crash.db")
    p, port = _server(db)
    clients = _clients(tmp, port, n_clients, "crash")
    t0 = time.perf_counter()
    ths = _submit_all(clients, n_events)
    n = n_clients * n_events
    while sum(c.stats["acked"] for c in clients) < n * kill_fraction:
        time.sleep(0.005)
    p.send_signal(signal.SIGKILL)
    p.wait()
    t_kill = time.perf_counter() - t0
    acked_before = set().union(*[set(c.acked_keys) for c in clients])
    p2, _ = _server(db, port)
    t_restart = time.perf_counter() - t0
    try:
        for t in ths:
            t.join()
        ok = all(c.flush(600) for c in clients)
        wall = time.perf_counter() - t0
        resent = sum(c.stats["resent"] for c in clients)
        reconnects = sum(c.stats["reconnects"] for c in clients)
        for c in clients:
            c.close()
    finally:
        p2.send_signal(signal.SIGTERM)
        out, _ = p2.communicate(timeout=30)
    storage = {}
    for line in out.splitlines():
        if line.startswith("{"):
            storage = json.loads(line).get("storage", {})
    chk, keys = _db_check(db, n_clients, n_events)
    missing_acked = len(acked_before - keys)
    return dict(
        clients=n_clients,
        events_per_client=n_events,
        killed_at_s=t_kill,
        restarted_at_s=t_restart,
        acked_before_kill=len(acked_before),
        acked_before_kill_missing=missing_acked,
        resent_after_restart=resent,
        reconnects=reconnects,
        duplicates_recognised_by_server=storage.get("duplicates"),
        all_flushed=ok,
        wall_s=wall,
        **chk,
        passed=bool(
            ok and missing_acked == 0 and chk["lost"] == 0 and chk["duplicated"] == 0 and chk["unexpected"] == 0
        ),
    )


def bench_fuzz(tmp, n_examples):
    """Random byte streams at a live server (and at the serial decoders, when present)."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from sensorcal_jax.acquisition.server import ServerThread

    res = {}
    with ServerThread(os.path.join(tmp, "fuzz.db"), TOKEN, port=0, hello_timeout=2, idle_timeout=2) as srv:
        count = dict(n=0, good=0)

        @settings(max_examples=n_examples, deadline=None, database=None, suppress_health_check=list(HealthCheck))
        @given(junk=st.binary(max_size=4000), authed=st.booleans(), newline=st.booleans())
        def one(junk, authed, newline):
            s = socket.create_connection(("127.0.0.1", srv.port), timeout=10)
            try:
                if authed:
                    s.sendall(f"HELLO fuzz {TOKEN}\n".encode())
                s.sendall(junk + (b"\n" if newline else b""))
            except OSError:
                pass
            s.close()
            count["n"] += 1
            # a well-formed client is still served
            g = socket.create_connection(("127.0.0.1", srv.port), timeout=10)
            f = g.makefile("rb")
            g.sendall(f"HELLO good {TOKEN}\nEV good {count['n']} 0.0\n".encode())
            assert f.readline().startswith(b"OK ")
            assert f.readline() == b"ACK good %d\n" % count["n"]
            g.close()
            count["good"] += 1

        t0 = time.perf_counter()
        one()
        res["server"] = dict(
            examples=count["n"],
            good_events_accepted=count["good"],
            wall_s=time.perf_counter() - t0,
            stats=dict(srv.server.stats),
            passed=count["good"] == count["n"] and count["n"] > 0,
        )
    from sensorcal_jax.acquisition.serial import TextLineDecoder, TinyOSDecoder, encode_frame, encode_text_line

    def fuzz_decoder(make, valid):
        cnt = dict(n=0, good=0, worst_s=0.0)

        @settings(max_examples=n_examples, deadline=None, database=None, suppress_health_check=list(HealthCheck))
        @given(junk=st.binary(max_size=4000), chunk=st.integers(1, 64))
        def one(junk, chunk):
            dec = make()
            k = cnt["n"] + 1
            stream = junk + valid(k)
            t1 = time.perf_counter()
            evs = []
            for i in range(0, len(stream), chunk):
                evs += dec.feed(stream[i : i + chunk])
            cnt["worst_s"] = max(cnt["worst_s"], time.perf_counter() - t1)
            cnt["n"] += 1
            assert evs and evs[-1].node_id == k % 65536  # the well-formed frame after the junk is decoded
            cnt["good"] += 1

        t0 = time.perf_counter()
        one()
        return dict(
            examples=cnt["n"],
            valid_frame_decoded=cnt["good"],
            worst_feed_s=cnt["worst_s"],
            wall_s=time.perf_counter() - t0,
            passed=cnt["good"] == cnt["n"] and cnt["n"] > 0,
        )

    res["serial_tinyos"] = fuzz_decoder(TinyOSDecoder, lambda k: b"\x7e" + encode_frame(k % 65536, k % 65536, k))
    res["serial_text"] = fuzz_decoder(TextLineDecoder, lambda k: b"\n" + encode_text_line(k % 65536, k % 65536))
    return res


def main(argv=None):
    ap = script_parser("bench_acquisition", __doc__)
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--events", type=int, default=2000)
    ap.add_argument("--fuzz-examples", type=int, default=300)
    ap.add_argument("--out", default="runs/bench_acquisition")
    ap.add_argument("--only", choices=["load", "paced", "crash", "fuzz", "camera"], action="append")
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    parts = a.only or ["load", "paced", "crash", "fuzz", "camera"]
    out = dict(machine=dict(cpus=os.cpu_count(), python=platform.python_version(), platform=platform.platform()))
    with tempfile.TemporaryDirectory() as tmp:
        if "load" in parts:
            out["load"] = bench_load(tmp, a.clients, a.events)
        if "paced" in parts:
            out["paced"] = bench_paced(tmp, a.clients, 200, 20.0)
        if "crash" in parts:
            out["crash"] = bench_crash(tmp, a.clients, a.events)
        if "fuzz" in parts:
            out["fuzz"] = bench_fuzz(tmp, a.fuzz_examples)
        if "camera" in parts:
            try:
                from experiments.bench_camera import bench_camera
            except ImportError as e:  # no OpenCV
                out["camera"] = dict(skipped=str(e))
            else:
                out["camera"] = bench_camera()
    with open(os.path.join(a.out, "bench_acquisition.json"), "w") as f:
        json.dump(out, f, indent=2, default=float)
    print(f"{'part':<8} {'result':<7} figures")
    if "load" in out:
        L = out["load"]
        print(
            f"{'load':<8} {'PASS' if L['passed'] else 'FAIL':<7} {L['clients']}x{L['events_per_client']} events: "
            f"lost {L['lost']}, duplicated {L['duplicated']}, {L['events_per_s']:.0f} events/s, ack latency "
            f"p50 {L['ack_latency_p50_ms']:.1f} ms, p99 {L['ack_latency_p99_ms']:.1f} ms"
        )
    if "paced" in out:
        L = out["paced"]
        print(
            f"{'paced':<8} {'PASS' if L['passed'] else 'FAIL':<7} {L['clients']}x{L['events_per_client']} events at "
            f"{L['rate_hz_per_client']:g} Hz each: lost {L['lost']}, duplicated {L['duplicated']}, ACK latency "
            f"p50 {L['ack_latency_p50_ms']:.1f} ms, p99 {L['ack_latency_p99_ms']:.1f} ms"
        )
    if "crash" in out:
        C = out["crash"]
        print(
            f"{'crash':<8} {'PASS' if C['passed'] else 'FAIL':<7} SIGKILL at {C['killed_at_s']:.1f} s after "
            f"{C['acked_before_kill']} ACKs: {C['acked_before_kill_missing']} of them missing; final lost "
            f"{C['lost']}, duplicated {C['duplicated']}, resent {C['resent_after_restart']}, "
            f"duplicates recognised {C['duplicates_recognised_by_server']}"
        )
    if "fuzz" in out:
        for k, v in out["fuzz"].items():
            shown = json.dumps({x: y for x, y in v.items() if x != "stats"}, default=float)
            print(f"{'fuzz':<8} {'PASS' if v.get('passed') else 'FAIL':<7} {k}: {shown}")
    if "camera" in out:
        c = out["camera"]
        print(f"{'camera':<8} {'PASS' if c.get('passed') else 'FAIL':<7} {json.dumps(c, default=float)}")
    print(f"wrote {os.path.join(a.out, 'bench_acquisition.json')}")
    ok = all(v.get("passed", False) for k, v in out.items() if k in ("load", "paced", "crash", "camera")) and all(
        v.get("passed", False) for v in out.get("fuzz", {}).values()
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
