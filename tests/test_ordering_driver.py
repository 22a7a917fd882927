"""python -m experiments.ordering end to end (real subprocesses, real files)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(args, cwd=ROOT):
    return subprocess.run(
        [sys.executable, "-m", "experiments.ordering", *args, "--quiet"],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_quick_config_end_to_end(tmp_path):
    out = tmp_path / "q"
    p = _run(["configs/ordering/quick.yaml", "--out", str(out)])
    assert p.returncode == 0, p.stderr
    for f in ("config.resolved.yaml", "topology.json", "summary.json", "topology.png", "sweep.png"):
        assert (out / f).is_file(), f
    rec = json.loads((out / "topology.json").read_text())
    assert {"sensors", "edges", "tally", "n_agents", "n_curve", "hamming"} <= set(rec)
    assert all(f"{a}->{b}" in rec["tally"] for a, b in rec["edges"])
    assert rec["hamming"] == rec["missed_edges"] + rec["extra_edges"]
    assert set(rec["methods"]) == {"threshold", "nico", "exact", "greedy_prune"}
    s = json.loads((out / "summary.json").read_text())
    assert len(s["cells"]) == 2 and s["checks"]
    for c in s["cells"]:
        for st in c["methods"].values():
            assert st["n_trials"] == 2 and len(st["hamming"]) == 2
            assert st["mean_hamming"] == pytest.approx(np.mean(st["hamming"]))
            assert 0 <= st["mean_hamming_undirected"] <= st["mean_hamming"]
    # the exact cover is never larger than the greedy's (same lists)
    assert "check" in p.stdout


def _file_config(tmp_path, data_file, **inference):
    cfg = {
        "name": "f",
        "data": {"file": str(data_file)},
        "inference": {"methods": ["greedy", "threshold"], **inference},
    }
    p = tmp_path / "f.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return p


def _simulated_sequence(n=3000):
    from sensorcal_jax.sim.planar_graphs import random_planar_graph
    from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic

    rng = np.random.default_rng(0)
    pos, und = random_planar_graph(6, n_edges=7, rng=rng, area=100.0)
    g = graph_from_undirected(pos, und)
    return g, simulate_traffic(g, 2, n, rng=rng)


def _file_run(tmp_path, form):
    g, tr = _simulated_sequence()
    tmp_path.mkdir(exist_ok=True)
    f = tmp_path / "data.csv"
    if form == "sensor":
        f.write_text("sensor\n" + "".join(f"s{s}\n" for s in tr.sensor))
    else:
        rows = list(zip(tr.times, tr.sensor))
        np.random.default_rng(1).shuffle(rows)  # rows in any order: the times order them
        f.write_text("time,sensor\n" + "".join(f"{float(t)!r},s{s}\n" for t, s in rows))
    out = tmp_path / "out"
    p = _run([str(_file_config(tmp_path, f, rule="knee")), "--out", str(out)])
    assert p.returncode == 0, p.stderr
    return g, json.loads((out / "topology.json").read_text())


def test_file_input_both_forms_search_n(tmp_path):
    recs = {}
    for form in ("sensor", "time,sensor"):
        g, rec = _file_run(tmp_path / form.replace(",", "_"), form)
        assert rec["n_agents_searched"] and [c["n_agents"] for c in rec["n_curve"]] == list(range(1, 11))
        assert rec["file_has_times"] == (form == "time,sensor")
        truth = {(f"s{a}", f"s{b}") for a, b in g.edges}
        got = {tuple(e) for e in rec["edges"]}
        assert rec["n_agents"] == 2 and len(truth ^ got) <= 2  # 2 agents, 3000 detections
        recs[form] = rec
    a, b = recs.values()
    assert (
        a["edges"] == b["edges"]
        and a["tally"] == b["tally"]
        and a["n_curve"][0]["n_edges"] == b["n_curve"][0]["n_edges"]
    )


def test_default_config_on_a_file_with_one_added_key(tmp_path):
    """configs/ordering/default.yaml runs on a file given as data: {file: PATH} and nothing else."""
    g, tr = _simulated_sequence()
    f = tmp_path / "seq.csv"
    f.write_text("sensor\n" + "".join(f"s{s}\n" for s in tr.sensor))
    cfg = yaml.safe_load(open(os.path.join(ROOT, "configs/ordering/default.yaml")))
    cfg["data"] = {"file": str(f)}
    p = tmp_path / "d.yaml"
    p.write_text(yaml.safe_dump(cfg))
    r = _run([str(p), "--out", str(tmp_path / "o")])
    assert r.returncode == 0, r.stderr
    rec = json.loads((tmp_path / "o" / "topology.json").read_text())
    assert rec["n_agents_searched"] and rec["n_agents"] == 2 and "threshold" in rec["methods"]


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "is empty"),
        ("when,where\n1,a\n", "line 1: no 'sensor' column"),
        ("time,sensor\n1.0,a\n2.0,a\n3.0,a\n", "only 1 distinct sensor"),
        ("time,sensor\n1.0,a\nlater,b\n", "line 3: time 'later' is not a number"),
        ("sensor\na\nb\na\n", "longer than the sequence"),
    ],
)
def test_bad_files_exit_2_naming_file_and_line(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    p = _run([str(_file_config(tmp_path, f, n_agents=4)), "--out", str(tmp_path / "o")])
    assert p.returncode == 2
    assert "bad.csv" in p.stderr and match in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "cfg, match",
    [
        ({"inference": {"methods": ["greedy", "magic"]}}, "inference.methods"),
        ({"sweep": {"data.n_nodes": [5, 6]}}, "sweep.data.n_nodes: unknown key"),
        ({"inference": {"rule": "elbow"}}, "inference.rule"),
        ({"targets": [{"method": "greedy", "metric": "mean_hamming"}]}, "targets[0]"),
        ({"data": {"file": "x.csv", "n_nodes": 5}}, "data.file given together"),
        ({"needed": {"hamming_max": 2}}, "needed.hamming_max"),
        ({"colour": "red"}, "unknown key 'colour'"),
    ],
)
def test_bad_configs_exit_2(tmp_path, capsys, cfg, match):
    """In process (the subprocess path of the same main is covered above)."""
    from experiments.ordering import main

    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(cfg))
    assert main([str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert match in err, err


def test_bench_mode(tmp_path, capsys):
    from experiments.ordering import main

    p = tmp_path / "b.yaml"
    p.write_text(
        yaml.safe_dump(
            {
                "name": "b",
                "bench": {
                    "n_observations": 5000,
                    "n_nodes": 6,
                    "n_edges": 8,
                    "n_agents": 2,
                    "repeats": 2,
                    "greedy_max_s": 60.0,
                },
            }
        )
    )
    assert main([str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    b = s["bench"]
    assert set(b["methods"]) == {"greedy", "threshold", "nico"} and len(b["methods"]["greedy"]["times_s"]) == 2
    assert s["checks"]["greedy_wall_time"]["pass"]


@pytest.mark.slow
def test_warm_start_mode(tmp_path):
    l2 = tmp_path / "l2.yaml"
    l2.write_text(
        yaml.safe_dump(
            {
                "name": "l2",
                "seed": 1,
                "trials": 1,
                "data": {"n_nodes": 6, "edge_ratio": 1.5, "n_agents": 2, "n_observations": 1000},
                "inference": {"n_agents_grid": [2, 3], "ln_ssl_grid": [-10.0], "K": 6, "max_iter": 4},
            }
        )
    )
    cfg = tmp_path / "w.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "name": "w",
                "warm_start": {"level_one_config": "configs/topology/quick.yaml", "level_two_config": str(l2)},
            }
        )
    )
    p = _run([str(cfg), "--out", str(tmp_path / "o")])
    assert p.returncode == 0, p.stderr
    ws = json.loads((tmp_path / "o" / "summary.json").read_text())["warm_start"]
    assert ws["level_one"]["trials"] == 2 and len(ws["level_one"]["per_trial"]) == 2
    for r in ws["level_one"]["per_trial"]:
        assert r["cold"]["n_iterations"] >= 1 and r["warm"]["n_iterations"] >= 1
    lt = ws["level_two"]["per_trial"][0]
    assert lt["cold"]["n_cells"] == lt["warm"]["n_cells"] == 2


def test_bench_ordering_entry_point_runs_the_bench_config(tmp_path):
    """python -m experiments.bench_ordering is the ordering driver on configs/ordering/bench.yaml (small here)."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "experiments.bench_ordering",
            "--out",
            str(tmp_path / "b"),
            "--quiet",
            "--no-plots",
            "--set",
            "bench.n_observations=5000",
            "--set",
            "bench.repeats=1",
            "--set",
            "bench.methods=[greedy]",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=repo,
    )
    assert out.returncode == 0, out.stderr
    s = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert "greedy" in json.dumps(s)
