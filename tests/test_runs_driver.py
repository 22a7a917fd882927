"""A driver declared once (sensorcal_jax.runs.cli.Driver): its command line and its Python entry write the same
run folder; the package imports without JAX and in one direction."""

import json
import os
import subprocess
import sys

import pytest
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = {"experiment": "single", "seed": 3, "trials": 1, "world": {"n_nodes": 6}, "output": {"plots": False}}


def _strip(s):
    from sensorcal_jax.runs.store import TIMING

    return {k: v for k, v in s.items() if not TIMING.search(k)}


def test_driver_call_and_command_line_write_the_same_folder(tmp_path):
    import experiments.exploration as drv
    from sensorcal_jax.runs import Driver, load_run

    assert isinstance(drv.DRIVER, Driver) and drv.DRIVER.prog == "python -m experiments.exploration"
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump(TINY))
    assert drv.main([str(cfg), "--out", str(tmp_path / "cli"), "--quiet"]) == 0
    s = drv.DRIVER(str(cfg), out=str(tmp_path / "py"), overrides={"seed": 3})
    for d in ("cli", "py"):
        assert {"config.resolved.yaml", "summary.json", "provenance.json"} <= set(os.listdir(tmp_path / d))
    a = json.loads((tmp_path / "cli" / "summary.json").read_text())
    assert _strip(a) == _strip(json.loads(json.dumps(s))) == _strip(load_run(tmp_path / "py").summary)
    assert (tmp_path / "cli" / "config.resolved.yaml").read_text() == (
        tmp_path / "py" / "config.resolved.yaml"
    ).read_text()
    prov = json.loads((tmp_path / "py" / "provenance.json").read_text())
    assert prov["command"].startswith("python -m experiments.exploration ") and "--set seed=3" in prov["command"]


def test_driver_call_refuses_a_sweep_and_names_bad_keys(tmp_path):
    import experiments.exploration as drv
    from sensorcal_jax.runs import ConfigError

    with pytest.raises(ConfigError, match="sweep"):
        drv.DRIVER(dict(TINY, sweep={"seeds": 2}), out=str(tmp_path / "o"))
    with pytest.raises(ConfigError, match="unknown key 'world.n_nodez'"):
        drv.DRIVER(TINY, out=str(tmp_path / "o"), overrides={"world.n_nodez": 5})


def test_the_package_imports_without_jax_and_in_one_direction():
    code = (
        "import sys, importlib\n"
        "order = ['config', 'settings', 'targets', 'sweep', 'store', 'folder', 'warn', 'executors', 'cli', 'load']\n"
        "seen = set()\n"
        "for m in order:\n"
        "    before = set(sys.modules)\n"
        "    importlib.import_module('sensorcal_jax.runs.' + m)\n"
        "    new = {n.split('.')[-1] for n in set(sys.modules) - before if n.startswith('sensorcal_jax.runs.')}\n"
        "    later = new & set(order[order.index(m) + 1:])\n"
        "    assert not later, (m, later)\n"
        "import sensorcal_jax.runs.__main__\n"
        "print('jax' in sys.modules)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "False", r.stderr


def test_old_private_modules_forward_and_store_compare_runs_from_both_names(tmp_path):
    import experiments._config as c
    import experiments._store as s
    import experiments._sweep as w
    from sensorcal_jax.runs import config, store, sweep

    assert c.merge_defaults is config.merge_defaults and s.RunStore is store.RunStore and w.expand is sweep.expand
    t = tmp_path / "p.csv"
    t.write_text("point,seed,x,wall_time_s\na,1,2.5,3.0\n")
    for mod in ("sensorcal_jax.runs", "experiments._store"):
        r = subprocess.run(
            [sys.executable, "-m", mod, "compare", str(t), str(t)],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=120,
        )
        assert r.returncode == 0 and r.stdout.startswith("equal: 1 rows"), (mod, r.stdout, r.stderr)


def test_a_sweep_store_removes_a_killed_writers_table_temporaries(tmp_path):
    """A SIGKILL during the points.csv write leaves points.csv.tmp<pid>; the next sweep into the folder, once it
    holds the lock (no other writer), removes it and the parquet temporary, and nothing else."""
    from sensorcal_jax.runs.store import RunStore

    for name in ("points.csv.tmp4242", "points.parquet.tmp", "points.csv", "notes.tmp"):
        (tmp_path / name).write_text("x")
    store = RunStore(str(tmp_path), [], [])
    store.lock()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.tmp", "points.csv", "sweep.lock"]
