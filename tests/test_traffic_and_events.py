"""The Ch.3 traffic simulator and the events CSV format."""

from __future__ import annotations

import numpy as np
import pytest

from sensorcal_jax.io.events import events_from_arrays, load_events, save_events
from sensorcal_jax.sim.traffic import TrafficGraph, graph_from_undirected, simulate_traffic

POS = np.array([[0, 0], [30, 0], [30, 30], [0, 30], [15, 45]], float)
UND = [(0, 1), (1, 2), (2, 3), (3, 0), (2, 4), (3, 4)]


def _graph():
    return graph_from_undirected(POS, UND, speed=1.0)


def test_walks_follow_edges_and_are_seeded():
    g = _graph()
    a = simulate_traffic(g, 3, 2000, rng=1)
    b = simulate_traffic(g, 3, 2000, rng=1)
    np.testing.assert_array_equal(a.times, b.times)
    assert np.all(np.diff(a.times) >= 0)
    edges = {tuple(e) for e in g.edges}
    for ag in range(3):
        s = a.sensor[a.agent == ag]
        assert all((int(x), int(y)) in edges for x, y in zip(s[:-1], s[1:]))
    # uniform choice of the next edge: from vertex 2 (degree 3) each neighbour ~1/3
    nxt = []
    for ag in range(3):
        s = a.sensor[a.agent == ag]
        nxt += [int(y) for x, y in zip(s[:-1], s[1:]) if x == 2]
    n = len(nxt)
    for v in (1, 3, 4):
        p = nxt.count(v) / n
        assert abs(p - 1 / 3) < 5 * np.sqrt(2 / 9 / n)


def test_delays_are_normal_with_sd_sqrt_mean():
    g = _graph()
    tr = simulate_traffic(g, 2, 6000, rng=2)
    dts = []
    for ag in range(2):
        m = tr.agent == ag
        s, t = tr.sensor[m], tr.times[m]
        dts += [dt for x, y, dt in zip(s[:-1], s[1:], np.diff(t)) if (x, y) == (0, 1)]
    dts = np.asarray(dts)
    mu = 30.0
    se = np.sqrt(mu) / np.sqrt(len(dts))
    assert abs(dts.mean() - mu) < 5 * se
    assert abs(dts.std() - np.sqrt(mu)) < 5 * np.sqrt(mu) / np.sqrt(2 * len(dts))


def test_noise_fractions():
    g = _graph()
    tr = simulate_traffic(g, 4, 4000, rng=3, white_noise=0.1, systematic_noise=0.2)
    assert np.sum(tr.agent == -1) == 400
    frac = tr.delayed[tr.agent >= 0].mean()
    assert abs(frac - 0.2) < 5 * np.sqrt(0.2 * 0.8 / 3600)
    assert np.all(np.diff(tr.times) >= 0)


def test_graph_validation():
    with pytest.raises(ValueError, match="no out-edge"):
        TrafficGraph(3, np.array([[0, 1], [1, 0]]), np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="self-loop"):
        TrafficGraph(2, np.array([[0, 0], [1, 0]]), np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="mean_delay"):
        TrafficGraph(2, np.array([[0, 1], [1, 0]]), np.array([1.0, -1.0]))
    with pytest.raises(ValueError, match="white_noise"):
        simulate_traffic(_graph(), 2, 10, white_noise=1.5)
    A = _graph().transition_matrix()
    np.testing.assert_allclose(A.sum(1), 1.0)


def test_events_csv_roundtrip_and_sorting(tmp_path):
    p = tmp_path / "e.csv"
    p.write_text("sensor,time,extra\nb,3.5,x\na,1.0,y\nmote-10,2.0,z\nmote-9,2.0,w\n\n")
    ev = load_events(p)
    assert list(ev.times) == [1.0, 2.0, 2.0, 3.5]
    assert ev.sensor_labels() == ["a", "mote-10", "mote-9", "b"]  # ties kept in file order
    assert ev.labels == ("a", "b", "mote-9", "mote-10")  # natural order
    save_events(tmp_path / "f.csv", ev)
    ev2 = load_events(tmp_path / "f.csv")
    assert ev2.sensor_labels() == ev.sensor_labels() and np.array_equal(ev2.times, ev.times)


@pytest.mark.parametrize(
    "text,match",
    [
        ("t,sensor\n1,a\n", "missing column"),
        ("time,sensor\n1,a\nabc,b\n", "line 3: time 'abc' is not a number"),
        ("time,sensor\n1,a\ninf,b\n", "not finite"),
        ("time,sensor\n1,a\nnan,b\n", "not finite"),
        ("time,sensor\n1,a\n2,a\n", "only 1 distinct sensor"),
        ("", "empty"),
        ("time,sensor\n", "no events"),
        ("time,sensor\n1,a\n2\n", "line 3: expected 2 fields"),
        ("time,sensor\n1,a\n2, \n", "empty sensor"),
    ],
)
def test_events_csv_errors(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_events(p)


def test_events_binary_garbage_and_missing(tmp_path):
    p = tmp_path / "bin.csv"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ValueError):
        load_events(p)
    with pytest.raises(ValueError, match="does not exist"):
        load_events(tmp_path / "nope.csv")
    with pytest.raises(ValueError, match="unknown sensor ids"):
        events_from_arrays([1.0, 2.0], ["a", "zz"], labels=["a", "b"])


# awkward doubles: more digits than %.6f keeps, tiny, negative, sums that are not what they look like
EXACT_TIMES = [1765826439.1234567, 0.1 + 0.2, 1e-7, -3.25, 123456789.98765432, 5e-324, 1.7e9 + 1 / 3]


def test_every_writer_round_trips_exactly(tmp_path):
    """CsvSink, the server's export and save_events write one format; load_events reads
    back the very same doubles and labels."""
    from sensorcal_jax.acquisition.sink import CsvSink
    from sensorcal_jax.acquisition.store import EventStore, export_csv

    labels = ["cam-1", "mote-2"]
    rows = [(t, labels[k % 2]) for k, t in enumerate(EXACT_TIMES)]
    expect = sorted(rows, key=lambda r: r[0])  # load_events sorts by time (all distinct here)

    sink = CsvSink(tmp_path / "sink.csv")
    for t, s in rows:
        sink.submit(s, t)
    sink.close()

    store = EventStore(tmp_path / "events.db")
    store.insert_events([(s, k, t, t, "c") for k, (t, s) in enumerate(rows)])
    store.close()
    assert export_csv(tmp_path / "events.db", tmp_path / "export.csv") == len(rows)

    save_events(tmp_path / "saved.csv", events_from_arrays([t for t, _ in rows], [s for _, s in rows]))

    for name in ("sink.csv", "export.csv", "saved.csv"):
        text = (tmp_path / name).read_text()
        assert text.splitlines()[0] == "time,sensor", name
        ev = load_events(tmp_path / name)
        assert [(float(t), s) for t, s in zip(ev.times, ev.sensor_labels())] == expect, name
    # the three files are the same bytes up to row order (the sink appends in submit order)
    sink_rows = (tmp_path / "sink.csv").read_text().splitlines()
    assert sorted(sink_rows) == sorted((tmp_path / "export.csv").read_text().splitlines())
    assert (tmp_path / "export.csv").read_text() == (tmp_path / "saved.csv").read_text()


def test_labels_that_need_csv_quoting_round_trip(tmp_path):
    ev = events_from_arrays([2.0, 1.0, 3.0], ['door "north", left', "a", "b\nc"])
    save_events(tmp_path / "q.csv", ev)
    back = load_events(tmp_path / "q.csv")
    assert back.sensor_labels() == ["a", 'door "north", left', "b\nc"]
    assert list(back.times) == [1.0, 2.0, 3.0]
