"""End to end: simulated agents walk a known graph (the Ch.3 simulator), one
camera-style client per sensor sends the detections to a real server on
loopback, the CLI exports events.csv, the export matches the simulation, and
the topology driver (its command line, ``experiments.topology.main``) recovers
the graph from the exported file."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import numpy as np

from sensorcal_jax.acquisition.client import EventClient
from sensorcal_jax.acquisition.server import ServerThread
from sensorcal_jax.io.events import load_events
from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic

TOKEN = "e2e-token"


def test_simulated_traffic_through_server_to_events_csv_to_topology(tmp_path):
    pos = np.array([[0, 0], [30, 0], [30, 30], [0, 30], [15, 45], [45, 15]], float)
    und = [(0, 1), (1, 2), (2, 3), (3, 0), (2, 4), (3, 4), (1, 5), (2, 5)]
    graph = graph_from_undirected(pos, und)
    tr = simulate_traffic(graph, n_agents=3, n_observations=600, rng=7)
    base = time.time() - tr.times[-1] - 60.0  # the walk happened in the last few minutes
    labels = [f"cam-{v}" for v in range(6)]
    with ServerThread(tmp_path / "events.db", TOKEN, port=0) as srv:
        clients = {
            v: EventClient("127.0.0.1", srv.port, labels[v], TOKEN, outbox=tmp_path / f"ob{v}.db") for v in range(6)
        }

        def camera(v):  # each camera reports its own detections, in its own thread
            for t in tr.times[tr.sensor == v]:
                clients[v].submit(labels[v], base + t)

        ths = [threading.Thread(target=camera, args=(v,)) for v in range(6)]
        t_start = time.time()
        for t in ths:
            t.start()
        for t in ths:
            t.join()
        for c in clients.values():
            assert c.flush(30)
            c.close()
        delivery = time.time() - t_start  # every event was stamped by the server within this interval
        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "sensorcal_jax.acquisition.server",
                "export",
                "--db",
                str(tmp_path / "events.db"),
                "--out",
                str(tmp_path / "events.csv"),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert out.returncode == 0, out.stderr
    ev = load_events(tmp_path / "events.csv")
    assert len(ev) == 600
    # per sensor, the same detections at the same times: server time = receipt - age, so only the time between
    # the client computing the age and the server reading the event separates them: never negative (beyond clock
    # resolution) and never longer than the whole delivery took (a fixed bound measures this machine's load: with
    # the tests in two worker processes on a cold CI machine the lag grew to 0.2 s over the run, median 0.15 s).
    # The global order of two detections at different sensors closer than that can flip, so it is compared per
    # sensor.
    got = np.array(ev.sensor_labels())
    for v in range(6):
        t_got = np.sort(ev.times[got == labels[v]]) - base
        t_sim = np.sort(tr.times[tr.sensor == v])
        assert t_got.shape == t_sim.shape, labels[v]
        lag = t_got - t_sim
        assert lag.min() > -1e-3 and lag.max() <= delivery + 1e-3, (labels[v], lag.min(), lag.max(), delivery)

    # the exported file through the topology driver: Level One with the true N (3 agents)
    cfg = tmp_path / "topo.yaml"
    cfg.write_text(
        f"name: e2e\ndata: {{file: {tmp_path / 'events.csv'}}}\n"
        "inference: {n_agents: 3, ln_ssl: -10.0, K: 20, max_iter: 30, n_swap: 4}\n"
    )
    # the driver's command line in this process (main(argv)): ``python -m experiments.topology`` itself is run
    # by tests/test_sweep_cli.py (the Dask sweep); a subprocess would import JAX again for nothing
    from experiments import topology

    assert topology.main([str(cfg), "--out", str(tmp_path / "topo"), "--no-plots", "--quiet"]) == 0
    topo = json.loads((tmp_path / "topo" / "topology.json").read_text())
    assert sorted(topo["sensors"]) == sorted(labels)
    true_edges = {(labels[i], labels[j]) for i, j in graph.edges}
    assert {tuple(e) for e in topo["edges"]} == true_edges  # all 16 directed edges, nothing else


def test_camera_cli_sends_events_and_snapshots_to_server(tmp_path):
    """The camera entry point on a real video file, sending to a real server."""
    import sqlite3

    from test_acquisition_camera import crossings_video

    starts = [5.0, 10.0, 15.0]
    video = crossings_video(tmp_path / "cross.avi", starts, duration=19.0)
    t0 = time.time() - 120.0
    with ServerThread(tmp_path / "events.db", TOKEN, port=0, snapshot_dir=tmp_path / "snaps") as srv:
        (tmp_path / "token").write_text(TOKEN + "\n")
        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "sensorcal_jax.acquisition.camera",
                str(video),
                "--sensor",
                "cam-7",
                "--server",
                f"127.0.0.1:{srv.port}",
                "--token-file",
                str(tmp_path / "token"),
                "--outbox",
                str(tmp_path / "outbox.db"),
                "--upload-snapshots",
                "--t0",
                repr(t0),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert out.returncode == 0, out.stderr[-2000:]
        deadline = time.time() + 10
        while time.time() < deadline and len(list((tmp_path / "snaps").glob("*.jpg"))) < 3:
            time.sleep(0.1)
        con = sqlite3.connect(tmp_path / "events.db")
        rows = con.execute("SELECT sensor, seq, t FROM events ORDER BY t").fetchall()
        con.close()
    assert [(s, q) for s, q, _ in rows] == [("cam-7", 0), ("cam-7", 1), ("cam-7", 2)]
    for (_, _, t), s in zip(rows, starts):
        assert 0.0 <= t - (t0 + s) <= 0.5
    snaps = sorted(p.name for p in (tmp_path / "snaps").glob("*.jpg"))
    assert snaps == ["cam-7_0.jpg", "cam-7_1.jpg", "cam-7_2.jpg"]
    assert all(0 < (tmp_path / "snaps" / n).stat().st_size < 20000 for n in snaps)
