"""Sweeps through the drivers' command line: both executors, resume after SIGINT / SIGKILL, a failing point,
the one-point layout without sweep:, and bad specs naming the field.

The command line is each driver's ``main(argv)`` (argparse, the exit status, what it prints), run in this
process by :func:`_main` where the process itself is not what is tested (a subprocess pays the imports again:
about 2 s of CPU each); the signals, the Dask executor and ``python -m`` itself go through real subprocesses
(:func:`_cli`): the exploration driver's in the interrupted sweeps, the topology driver's in the Dask run.
"""

import csv
import glob
import importlib
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

from sensorcal_jax.runs.store import TIMING, compare_tables

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _cli(driver, *args, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", f"experiments.{driver}", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _main(capsys, driver, *args):
    """``python -m experiments.DRIVER ARGS`` in this process: the driver's ``main(argv)``, its exit status and
    what it printed, as a CompletedProcess."""
    main = importlib.import_module(f"experiments.{driver}").main
    capsys.readouterr()
    try:
        rc = main(list(map(str, args)))
    except SystemExit as e:  # argparse
        rc = e.code
    out = capsys.readouterr()
    return subprocess.CompletedProcess([driver, *args], rc, out.out, out.err)


def _table(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _write(tmp_path, name, cfg):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return p


def test_topology_sweep_same_table_on_local_and_dask_and_a_failing_point_is_recorded(tmp_path, capsys):
    bad = tmp_path / "broken.csv"
    bad.write_text("time,sensor\n1.0,a\nnot-a-time,b\n")
    # tests/test_load_run.py's TOPOLOGY_TINY shape (6 sensors, 2 agents, 400 observations, K = 4): the local run,
    # in this process, finds the MCEM programs compiled (about 17 s of CPU to compile them, 0.1 s to run a point)
    sim = {"data.n_nodes": 6, "data.edge_ratio": 1.5, "data.n_agents": 2, "data.n_observations": 400}
    cfg = _write(
        tmp_path,
        "topo.yaml",
        {
            "seed": 4,
            "inference": {"n_agents": 2, "ln_ssl": -10.0, "K": 4, "max_iter": 3},
            "output": {"plots": False},
            "sweep": {"grid": {"inference.max_iter": [3]}, "variants": [sim, {"data.file": str(bad)}], "seeds": [4, 9]},
        },
    )
    runs = {}
    for ex in ("local", "dask"):  # local: main() in this process; dask: python -m experiments.topology
        out = tmp_path / ex
        if ex == "local":
            r = _main(capsys, "topology", cfg, "--out", out, "--quiet", "--executor", ex)
        else:
            r = _cli("topology", cfg, "--out", out, "--quiet", "--executor", ex, "--workers", 2)
        assert r.returncode == 1, r.stderr  # a point failed; the others ran
        assert "6 ok" not in r.stdout and "2 ok, 2 failed" in r.stdout, r.stdout + r.stderr
        runs[ex] = out
    rows = _table(runs["local"] / "points.csv")
    assert len(rows) == 4 and len({r["point"] for r in rows}) == 4
    failed = [r for r in rows if r["status"] == "failed"]
    assert {r["data.file"] for r in failed} == {str(bad)} and all("broken.csv" in r["error"] for r in failed)
    rec = json.loads((runs["local"] / failed[0]["point"] / "point.json").read_text())
    assert rec["traceback"].startswith("Traceback") and "broken.csv" in rec["traceback"]
    ok = [r for r in rows if r["status"] == "ok"]
    assert all(r["aggregate.mean_hamming_per_edge"] != "" for r in ok) and [r["seed"] for r in ok] == ["4", "9"]
    # the point folder: the driver's files and the provenance
    d = runs["dask"] / ok[0]["point"]
    assert {"summary.json", "config.resolved.yaml", "point.json"} <= set(os.listdir(d))
    prov = json.loads((d / "point.json").read_text())
    assert prov["status"] == "ok" and prov["seed"] == int(ok[0]["seed"])
    assert yaml.safe_load((d / "config.resolved.yaml").read_text())["seed"] == prov["seed"]
    for k in ("git_commit", "versions", "host", "pid"):
        assert k in prov["provenance"]
    assert prov["started"] <= prov["ended"] and "jax" in prov["provenance"]["versions"]
    # the same numbers on both executors, timing columns aside; and a real difference is seen
    assert compare_tables(runs["local"] / "points.csv", runs["dask"] / "points.csv") == []
    cols = list(rows[0])
    assert [c for c in cols if TIMING.search(c)] and "aggregate.mean_err_a" in cols
    r = _cli("_store", "compare", runs["local"] / "points.csv", runs["dask"] / "points.csv")
    assert r.returncode == 0 and "equal: 4 rows" in r.stdout
    changed = tmp_path / "changed.csv"
    text = (runs["dask"] / "points.csv").read_text().splitlines()
    i = cols.index("aggregate.mean_err_a")
    first_ok = next(n for n, line in enumerate(text) if ",ok," in line)
    cells = next(csv.reader([text[first_ok]]))
    cells[i] = repr(float(cells[i]) * (1 + 1e-15) + 1e-300)
    text[first_ok] = ",".join(f'"{c}"' if "," in c else c for c in cells)
    changed.write_text("\n".join(text) + "\n")
    assert any("aggregate.mean_err_a" in x for x in compare_tables(runs["local"] / "points.csv", changed))


def _exploration_cfg(tmp_path):
    return _write(
        tmp_path,
        "expl.yaml",
        {
            "seed": 3,
            "experiment": "single",
            "run": {"until": "coverage", "max_steps": 20000},
            "search": {"method": "beam", "n": 400},
            "output": {"plots": False},
            "sweep": {"grid": {"world.n_nodes": [9, 10, 11]}, "seeds": 3},
        },
    )  # ~0.2-2 s a point


@pytest.mark.parametrize(
    "sig, executor",
    [(signal.SIGINT, "local"), (signal.SIGKILL, "local"), pytest.param(signal.SIGINT, "dask", marks=pytest.mark.slow)],
)
def test_interrupted_sweep_reruns_only_the_missing_points(tmp_path, capsys, sig, executor):
    cfg, out = _exploration_cfg(tmp_path), tmp_path / "run"
    # SIGINT back to its default in the child: a pytest-xdist worker ignores SIGINT, children inherit an ignored
    # signal and Python then leaves it ignored (the sweep ran to the end: returncode 0 under -n 2)
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "experiments.exploration",
            str(cfg),
            "--out",
            str(out),
            "--quiet",
            "--executor",
            executor,
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    t0 = time.monotonic()
    while len(glob.glob(str(out / "*" / "point.json"))) < 1:  # the signal as soon as one point is done: the
        # other eight take seconds, so a loaded machine's scheduling delay does not let the sweep finish first
        assert p.poll() is None, p.communicate()
        assert time.monotonic() - t0 < 120
        time.sleep(0.02)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == (130 if sig == signal.SIGINT else -signal.SIGKILL), err
    first = {os.path.basename(os.path.dirname(f)): json.load(open(f)) for f in glob.glob(str(out / "*" / "point.json"))}
    assert 1 <= len(first) < 9, "the sweep finished before the signal: make its points slower"
    if sig == signal.SIGINT:  # the table was written on the way out, with the finished points only
        assert {r["point"] for r in _table(out / "points.csv")} == set(first)
    r = _main(capsys, "exploration", cfg, "--out", out, "--quiet")  # the rerun: this process
    assert r.returncode == 0, r.stderr
    assert f"{len(first)} done, {9 - len(first)} to run" in r.stderr
    rows = _table(out / "points.csv")
    assert len(rows) == 9 and len({x["point"] for x in rows}) == 9 and all(x["status"] == "ok" for x in rows)
    second_pid = None
    for x in rows:
        rec = json.loads((out / x["point"] / "point.json").read_text())
        if x["point"] in first:  # not rerun
            assert rec == first[x["point"]]
        else:
            assert second_pid in (None, rec["provenance"]["pid"])
            second_pid = rec["provenance"]["pid"]
            assert rec["provenance"]["pid"] not in {f["provenance"]["pid"] for f in first.values()}
    assert not glob.glob(str(out / "**" / "*.tmp*"), recursive=True)


def test_without_sweep_one_run_as_before_and_set_applies(tmp_path, capsys):
    cfg = _write(
        tmp_path,
        "one.yaml",
        {
            "seed": 3,
            "experiment": "single",
            "world": {"n_nodes": 6},
            "search": {"method": "beam", "n": 20},
            "output": {"plots": False},
        },
    )
    out = tmp_path / "one"
    r = _main(capsys, "exploration", cfg, "--out", out, "--set", "world.n_nodes=7", "--set", "seed=12")
    assert r.returncode == 0, r.stderr
    assert not (out / "points.csv").exists() and (out / "summary.json").exists()
    resolved = yaml.safe_load((out / "config.resolved.yaml").read_text())
    assert resolved["world"]["n_nodes"] == 7 and resolved["seed"] == 12 and resolved["name"] == "one"
    r = _main(capsys, "exploration", cfg, "--out", out, "--set", "world.n_nodez=7")
    assert r.returncode == 2 and "unknown key 'world.n_nodez'" in r.stderr
    r = _main(capsys, "exploration", cfg, "--out", out, "--set", "world.n_nodes=seven")
    assert r.returncode == 2 and "world.n_nodes" in r.stderr
    r = _main(capsys, "exploration", cfg, "--out", out, "--set", "world.n_nodes")
    assert r.returncode == 2 and "--set 'world.n_nodes': expected key=value" in r.stderr
    # --set can make a sweep of a plain config
    r = _main(
        capsys,
        "exploration",
        cfg,
        "--out",
        tmp_path / "sw",
        "--quiet",
        "--set",
        "sweep.grid.world.n_nodes=[5, 6]",
        "--set",
        "sweep.seeds=2",
    )
    assert r.returncode == 0, r.stderr
    assert [x["world.n_nodes"] for x in _table(tmp_path / "sw" / "points.csv")] == ["5", "5", "6", "6"]


@pytest.mark.parametrize(
    "sweep, msg",
    [
        ({"grid": {"world.n_nodez": [5, 6]}}, "bad.yaml: sweep: unknown key 'world.n_nodez' (allowed under world:"),
        ({"grid": {"world.n_nodes": []}}, "bad.yaml: sweep.grid.world.n_nodes must be a non-empty list"),
        ({"seeds": 0}, "bad.yaml: sweep.seeds must be a positive count"),
        (
            {"grid": {"world.n_nodes": [5, 1]}},
            "world.n_nodes must be an integer >= 2, got 1 (in the sweep point {'world.n_nodes': 1}",
        ),
    ],
)
def test_bad_sweep_specs_exit_2_naming_the_field(tmp_path, capsys, sweep, msg):
    cfg = _write(tmp_path, "bad.yaml", {"experiment": "single", "output": {"plots": False}, "sweep": sweep})
    r = _main(capsys, "exploration", cfg, "--out", tmp_path / "o")
    assert r.returncode == 2 and msg in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()  # nothing ran


def test_executor_flags_are_checked(tmp_path, capsys):
    cfg = _write(tmp_path, "c.yaml", {"data": {"n_sensors": 5}})
    r = _main(capsys, "pslp", cfg, "--workers", 2)
    assert r.returncode == 2 and "--workers needs --executor dask" in r.stderr
    r = _main(capsys, "pslp", cfg, "--scheduler", "tcp://127.0.0.1:1")
    assert r.returncode == 2 and "--scheduler needs --executor dask" in r.stderr


def test_a_point_is_done_only_with_its_record_and_growing_a_sweep_keeps_the_points_run(tmp_path, capsys):
    cfg = _write(
        tmp_path,
        "grow.yaml",
        {
            "seed": 8,
            "experiment": "single",
            "world": {"n_nodes": 6},
            "search": {"method": "beam", "n": 20},
            "output": {"plots": False},
            "sweep": {"grid": {"world.n_nodes": [5, 6]}, "seeds": 2},
        },
    )
    out = tmp_path / "run"
    assert _main(capsys, "exploration", cfg, "--out", out, "--quiet").returncode == 0
    rows = _table(out / "points.csv")
    assert len(rows) == 4
    # what a kill between the driver's summary.json and point.json leaves: the point runs again, afresh
    half = out / rows[1]["point"]
    (half / "point.json").unlink()
    (half / "stray.txt").write_text("left by a killed run")
    r = _main(capsys, "exploration", cfg, "--out", out, "--quiet")
    assert r.returncode == 0 and "3 done, 1 to run" in r.stderr, r.stderr
    assert not (half / "stray.txt").exists() and (half / "point.json").exists()
    again = _table(out / "points.csv")
    assert [x["point"] for x in again] == [x["point"] for x in rows]
    assert compare_tables(out / "points.csv", out / "points.csv") == []
    assert {k: v for k, v in again[1].items() if not TIMING.search(k)} == {
        k: v for k, v in rows[1].items() if not TIMING.search(k)
    }  # the same numbers again
    # more seeds and one more grid value: the four points run are kept, only the new ones run
    r = _main(
        capsys,
        "exploration",
        cfg,
        "--out",
        out,
        "--quiet",
        "--set",
        "sweep.seeds=3",
        "--set",
        "sweep.grid.world.n_nodes=[5, 6, 7]",
    )
    assert r.returncode == 0 and "4 done, 5 to run" in r.stderr, r.stderr
    grown = _table(out / "points.csv")
    assert len(grown) == 9 and {x["point"] for x in rows} <= {x["point"] for x in grown}
    log = json.loads((out / "sweep.json").read_text())["invocations"]
    assert [e["n_ran"] for e in log] == [4, 1, 5] and all(e["overhead_per_point_s"] > 0 for e in log)
    # a smaller sweep into the same folder: nothing to run, the other points' folders are left alone and
    # are not in its table; the points' records are untouched
    before = {x["point"]: (out / x["point"] / "point.json").read_text() for x in grown}
    r = _main(capsys, "exploration", cfg, "--out", out, "--quiet", "--set", "sweep.seeds=1")
    assert r.returncode == 0 and "2 done, 0 to run" in r.stderr and "7 folder(s) of other points left alone" in r.stderr
    assert len(_table(out / "points.csv")) == 2
    assert before == {k: (out / k / "point.json").read_text() for k in before}


@pytest.mark.slow
def test_scheduler_sends_the_points_to_an_existing_cluster(tmp_path):
    code = (
        "from distributed import LocalCluster; import time\n"
        "c = LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None)\n"
        "print(c.scheduler_address, flush=True); time.sleep(300)\n"
    )
    cluster = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        address = cluster.stdout.readline().strip()
        assert address.startswith("tcp://"), address
        cfg = _write(
            tmp_path,
            "c.yaml",
            {
                "seed": 2,
                "experiment": "single",
                "search": {"method": "beam", "n": 20},
                "output": {"plots": False},
                "sweep": {"grid": {"world.n_nodes": [5, 6]}, "seeds": 3},
            },
        )
        r = _cli(
            "exploration", cfg, "--out", tmp_path / "remote", "--quiet", "--executor", "dask", "--scheduler", address
        )
        assert r.returncode == 0, r.stderr
        assert _cli("exploration", cfg, "--out", tmp_path / "here", "--quiet").returncode == 0
        assert compare_tables(tmp_path / "here" / "points.csv", tmp_path / "remote" / "points.csv") == []
        log = json.loads((tmp_path / "remote" / "sweep.json").read_text())["invocations"][0]
        assert log["scheduler"] == address and log["n_workers"] == 2 and log["n_ran"] == 6
    finally:
        cluster.kill()
        cluster.wait()
    r = _cli("exploration", cfg, "--out", tmp_path / "x", "--executor", "dask", "--scheduler", address)
    assert r.returncode == 2 and f"--scheduler {address}: cannot connect" in r.stderr, r.stderr


def test_a_second_sweep_into_the_same_out_is_refused_naming_the_holder(tmp_path, capsys):
    import fcntl

    cfg = _write(
        tmp_path,
        "l.yaml",
        {
            "experiment": "single",
            "search": {"method": "beam", "n": 20},
            "output": {"plots": False},
            "sweep": {"seeds": 1},
        },
    )
    out = tmp_path / "o"
    out.mkdir()
    with open(out / "sweep.lock", "w") as f:  # as a running sweep holds it
        fcntl.flock(f, fcntl.LOCK_EX)
        f.write("4242")
        f.flush()
        r = _main(capsys, "exploration", cfg, "--out", out, "--quiet")
        assert r.returncode == 2 and f"--out {out}: another sweep (pid 4242) is writing to it" in r.stderr, r.stderr
    r = _main(capsys, "exploration", cfg, "--out", out, "--quiet")  # released: runs
    assert r.returncode == 0 and len(_table(out / "points.csv")) == 1
