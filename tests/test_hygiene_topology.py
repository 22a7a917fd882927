"""Issue 15 items 1, 2, 7 (topology): duplicated rows and stray sensors in an events file, and the edge
support every edge of topology.json carries; a property test of the events CSV reader (with issue 29's
physically impossible files: extra fields, decimal commas, every time equal, labels differing only in case)."""

import json
import warnings

import jax
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sensorcal_jax.io.events import EventsWarning, clean_events, events_from_arrays, load_events, save_events


def _traffic_csv(path, n=300, seed=3):
    from sensorcal_jax.sim.planar_graphs import random_planar_graph
    from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic

    rng = np.random.default_rng(seed)
    pos, und = random_planar_graph(4, edge_ratio=1.0, rng=rng, area=100.0)
    tr = simulate_traffic(graph_from_undirected(pos, und, speed=1.0), 2, n, rng=rng)
    save_events(path, events_from_arrays(tr.times, [f"cam-{s}" for s in tr.sensor]))
    return tr


def _quiet_load(path, **kw):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        ev = load_events(path, **kw)
    return ev, [str(x.message) for x in w if issubclass(x.category, EventsWarning)]


def test_a_file_appended_to_itself_loads_as_the_original(tmp_path):
    _traffic_csv(tmp_path / "clean.csv")
    text = (tmp_path / "clean.csv").read_text()
    (tmp_path / "dup.csv").write_text(text + "".join(text.splitlines(True)[1:]))
    clean, w0 = _quiet_load(tmp_path / "clean.csv")
    dup, w1 = _quiet_load(tmp_path / "dup.csv")
    assert w0 == [] and clean.hygiene["exact_duplicates_dropped"] == 0
    np.testing.assert_array_equal(dup.times, clean.times)
    np.testing.assert_array_equal(dup.sensor, clean.sensor)
    assert dup.labels == clean.labels
    assert dup.hygiene["exact_duplicates_dropped"] == len(clean) and dup.hygiene["n_rows"] == 2 * len(clean)
    assert len(w1) == 1 and f"dropped {len(clean)} exact duplicate" in w1[0] and "dup.csv" in w1[0]


def _near_reference(times, sensors, dead_time):
    """Plain loop: per sensor, consecutive distinct times closer than dead_time (exact copies removed)."""
    n = 0
    for lab in set(sensors):
        ts = sorted(set(t for t, s in zip(times, sensors) if s == lab))
        n += sum(1 for a, b in zip(ts[:-1], ts[1:]) if b - a < dead_time)
    return n


@settings(max_examples=40, deadline=2000, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.tuples(st.integers(0, 30), st.sampled_from(["a", "b", "c", "d"])), min_size=1, max_size=40),
    st.sampled_from([0.0, 0.5, 1.5, 4.0]),
    st.integers(1, 6),
)
def test_clean_events_against_a_plain_loop(rows, dead_time, min_events):
    times = [t * 0.5 for t, _ in rows]
    sensors = [s for _, s in rows]
    ev = events_from_arrays(times, sensors)
    uniq = sorted(set(zip(times, sensors)))
    counts = {lab: sum(1 for _, s in uniq if s == lab) for lab in set(sensors)}
    stray = {lab for lab, c in counts.items() if c < min_events}
    if len(stray) == len(counts):
        with pytest.raises(ValueError, match="min_events"):
            clean_events(ev, min_events, dead_time)
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EventsWarning)
        out = clean_events(ev, min_events, dead_time)
    h = out.hygiene
    assert h["exact_duplicates_dropped"] == len(rows) - len(uniq)
    assert h["near_duplicates"] == _near_reference(times, sensors, dead_time)
    assert h["sensors_dropped"] == {lab: counts[lab] for lab in stray}
    assert sorted(zip(out.times.tolist(), out.sensor_labels())) == [r for r in uniq if r[1] not in stray]
    assert np.all(np.diff(out.times) >= 0) and h["n_events"] == len(out)


def test_driver_drops_duplicates_and_strays_and_reports_support(tmp_path, capsys):
    """Items 1-2 end to end: the driver's command line (``main``, in this process: its JAX compilation is then
    shared with the clean-file run below; tests/test_acquisition_e2e.py runs ``python -m experiments.topology``
    as a real subprocess) on a file with every row twice and two stray labels."""
    from experiments import topology

    _traffic_csv(tmp_path / "clean.csv", n=300)
    text = (tmp_path / "clean.csv").read_text()
    lines = text.splitlines(True)
    bad = text + "".join(lines[1:]) + f"{float(lines[5].split(',')[0]) + 0.3},ghost\n" + "1.0,zz-unknown\n"
    (tmp_path / "bad.csv").write_text(bad)
    cfg = {
        "data": {"file": str(tmp_path / "bad.csv"), "dead_time": 1e-9},
        "inference": {"n_agents": 2, "ln_ssl": -10.0, "K": 4, "max_iter": 2},
    }
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    out = tmp_path / "out"
    rc = topology.main([str(tmp_path / "c.yaml"), "--out", str(out), "--no-plots", "--quiet"])
    p = capsys.readouterr()
    assert rc == 0, p.err
    assert "warning: " in p.err and "dropped 300 exact duplicate" in p.err
    assert "'ghost' (1), 'zz-unknown' (1)" in p.err and "Traceback" not in p.err
    s = json.loads((out / "summary.json").read_text())
    h = s["data_hygiene"]
    assert h["exact_duplicates_dropped"] == 300 and h["n_rows"] == 602 and h["n_events"] == 300
    assert h["sensors_dropped"] == {"ghost": 1, "zz-unknown": 1} and h["stray_events_dropped"] == 2
    assert "300 events kept of 602 rows" in p.out
    t = json.loads((out / "topology.json").read_text())
    assert t["sensors"] == ["cam-0", "cam-1", "cam-2", "cam-3"]
    # the same answer as the clean file (same seed): no invented self-loops, no ghost edges
    cfg["data"]["file"] = str(tmp_path / "clean.csv")
    (tmp_path / "c0.yaml").write_text(yaml.safe_dump(cfg))
    assert topology.main([str(tmp_path / "c0.yaml"), "--out", str(tmp_path / "out0"), "--no-plots", "--quiet"]) == 0
    t0 = json.loads((tmp_path / "out0" / "topology.json").read_text())
    for k in ("sensors", "edges", "transition_matrix", "delay_mean", "edge_support", "edge_transitions"):
        assert t[k] == t0[k], k
    # every edge carries its support, aligned with "edges"
    assert [[e["from"], e["to"]] for e in t["edge_support"]] == t["edges"]
    for e in t["edge_support"]:
        assert e["transitions"] > 0 and 0.0 <= e["posterior_probability"] <= 1.0
    assert t["edge_support_samples"] == 4 * 2  # K samples x 2 chains
    P = np.array(t["edge_posterior_probability"])
    assert P.shape == (5, 5) and np.all((P >= 0) & (P <= 1))


def test_min_events_left_alone_for_the_simulator(tmp_path):
    from experiments import topology
    from sensorcal_jax.runs.config import ConfigError

    with pytest.raises(ConfigError, match="data.min_events applies to data.file only"):
        topology.resolve_config({"data": {"min_events": 3}})
    with pytest.raises(ConfigError, match="data.dead_time must be a number, got text '1s'"):
        topology.resolve_config({"data": {"file": "x.csv", "dead_time": "1s"}})
    with pytest.raises(ConfigError, match=r"data.dead_time must be a finite number >= 0 \(seconds\), got -1"):
        topology.resolve_config({"data": {"file": "x.csv", "dead_time": -1}})
    with pytest.raises(ConfigError, match="data.min_events must be an integer, got true/false"):
        topology.resolve_config({"data": {"file": "x.csv", "min_events": True}})


def _synthetic_result(rng, m=4, n=60, n_agents=3, K=3, C=2):
    from sensorcal_jax.models.ownership import OwnershipParams
    from sensorcal_jax.topology import TopologyResult

    times = np.sort(rng.uniform(0, 100, n))
    sensor = rng.integers(0, m, n).astype(np.int32)
    A = rng.dirichlet(np.ones(m + 1), size=m + 1)
    A[m, m] = 0
    A[m] /= A[m].sum()
    mu = rng.uniform(2, 20, (m, m))
    sd = rng.uniform(1, 8, (m, m))
    theta = OwnershipParams(A, mu, sd, np.float64(rng.choice([-8.0, -5.0, -3.0])))
    samples = rng.integers(0, n_agents, (K, n, C)).astype(np.int32)
    return TopologyResult(
        theta=theta,
        labels=tuple(f"s{i}" for i in range(m)),
        n_agents=n_agents,
        family=str(rng.choice(["truncnorm", "gamma"])),
        K=K,
        n_chains=C,
        history=[],
        converged=False,
        wall_time_s=0.0,
        samples=samples,
        times=times,
        sensor=sensor,
        settings={"min_sd": 0.5, "a_pseudocount": 0.0, "ss_pseudocount": 1.0},
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sample_edge_stats_match_the_numpy_reference(seed):
    from sensorcal_jax.topology.support import edge_support, numpy_sample_edge_stats, sample_edge_stats

    with jax.enable_x64(True):
        res = _synthetic_result(np.random.default_rng(seed))
        tr, A = sample_edge_stats(res)
        tr0, A0 = numpy_sample_edge_stats(res)
        np.testing.assert_array_equal(tr, tr0)
        np.testing.assert_allclose(A, A0, rtol=0, atol=1e-12)
        sup = edge_support(res)
    np.testing.assert_allclose(sup["transitions"], tr0.mean(0))
    np.testing.assert_array_equal(sup["posterior_probability"], (A0 > 0.1).mean(0))
    r = repr(res)
    assert r.startswith("TopologyResult(4 sensors, 60 observations") and len(r) < 300


# -- the property test of the events CSV reader ---------------------------------------------------------------
_VALID = "time,sensor\n" + "".join(
    f"{t!r},{s}\n" for t, s in [(1.5, "a"), (0.25, "b"), (3.0, "a"), (2.0, "c"), (2.5, "b"), (4.75, "c")]
)


def _base():
    return events_from_arrays(*zip(*[(float(r.split(",")[0]), r.split(",")[1]) for r in _VALID.splitlines()[1:]]))


@st.composite
def _mutations(draw):
    lines = _VALID.splitlines(True)
    kind = draw(
        st.sampled_from(
            [
                "shuffle",
                "duplicate",
                "blank",
                "extra_col",
                "crlf",
                "swap_cols",
                "bom",
                "byte",
                "delete",
                "truncate",
                "insert",
                "extra_field",
                "decimal_comma",
                "equal_times",
                "case",
            ]
        )
    )
    body = lines[1:]
    k = draw(st.integers(0, len(body) - 1))  # issue 29: what no detector network writes, refused saying what
    if kind == "extra_field":
        extra = draw(st.lists(st.sampled_from(["extra", "more", "", "1"]), min_size=1, max_size=3))
        body[k] = body[k].rstrip("\n") + "," + ",".join(extra) + "\n"
        return ("refused", "fields, got"), lines[0] + "".join(body)
    if kind == "decimal_comma":
        return ("refused", "decimal comma?"), lines[0] + "".join(
            body[:k] + [body[k].replace(".", ",", 1)] + body[k + 1 :]
        )
    if kind == "equal_times":
        t = draw(st.sampled_from(["0.0", "1.5", "1e9"]))
        return ("refused", "every time is equal"), lines[0] + "".join(t + "," + b.split(",")[1] for b in body)
    if kind == "case":
        body[k] = body[k].rstrip("\n").upper() + "\n"
        return ("refused", "differ only in case"), lines[0] + "".join(body)
    if kind == "shuffle":
        return True, lines[0] + "".join(draw(st.permutations(body)))
    if kind == "duplicate":
        extra = draw(st.lists(st.sampled_from(body), min_size=1, max_size=6))
        return True, _VALID + "".join(extra)
    if kind == "blank":
        i = draw(st.integers(1, len(lines)))
        return True, "".join(lines[:i] + ["\n"] + lines[i:])
    if kind == "extra_col":
        return True, "".join(l.rstrip("\n") + ",x\n" for l in lines)
    if kind == "bom":
        return True, "\ufeff" + _VALID
    if kind == "crlf":
        return True, _VALID.replace("\n", "\r\n")
    if kind == "swap_cols":
        return True, "".join(",".join(reversed(l.rstrip("\n").split(","))) + "\n" for l in lines)
    text = _VALID
    i = draw(st.integers(0, len(text) - 1))
    if kind == "byte":
        c = draw(st.characters(min_codepoint=0, max_codepoint=0x2FF))
        return False, text[:i] + c + text[i + 1 :]
    if kind == "delete":
        return False, text[:i] + text[i + 1 :]
    if kind == "truncate":
        return False, text[:i]
    c = draw(st.sampled_from(list(',"\n\r x-.e9+') + ["nan", "inf", "1e400", "\x00"]))
    return False, text[:i] + c + text[i:]


@settings(
    max_examples=150, deadline=2000, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(_mutations())
def test_events_csv_mutations_give_a_clean_error_or_the_same_events(tmp_path, mutation):
    same, text = mutation
    p = tmp_path / "m.csv"
    p.write_text(text, encoding="utf-8", newline="")
    base = _base()
    try:
        ev, _ = _quiet_load(p)
    except ValueError as e:
        assert same is not True, f"a harmless change was refused: {e}"
        msg = str(e)
        assert "m.csv" in msg, msg
        assert any(
            w in msg for w in ("line ", "header", "column", "sensor", "time", "empty", "no events", "CSV", "min_events")
        ), msg
        if isinstance(same, tuple):
            assert same[1] in msg, msg
        return
    assert not isinstance(same, tuple), f"a physically impossible file was accepted ({same[1]!r} expected)"
    if same:
        np.testing.assert_array_equal(ev.times, base.times)
        assert ev.sensor_labels() == base.sensor_labels() and ev.labels == base.labels
    else:  # a corrupted file that still parses: every event is one of its rows
        assert len(ev) >= 1 and np.all(np.isfinite(ev.times)) and ev.n_sensors >= 2


def test_arrays_with_exact_duplicates_are_deduplicated_with_a_warning():
    """The library path (arrays in a notebook) follows the CSV rule: exact duplicate (time, sensor) rows dropped
    and warned about; a sensor with few events is kept (only the file loader drops sparse sensors)."""
    import numpy as np

    from sensorcal_jax.io.events import EventsWarning
    from sensorcal_jax.topology.em import as_events

    t = np.array([0.5, 1.0, 2.0, 3.0, 4.0])
    s = np.array([0, 1, 2, 0, 1])
    clean = as_events((t, s))
    with pytest.warns(EventsWarning, match="dropped 3 exact duplicate"):
        dup = as_events((np.r_[t, t[:3]], np.r_[s, s[:3]]))
    np.testing.assert_array_equal(dup.times, clean.times)
    np.testing.assert_array_equal(dup.sensor, clean.sensor)
    assert dup.labels == clean.labels == ("0", "1", "2")
