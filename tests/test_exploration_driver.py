"""The Ch.5 experiment driver end to end: real config files, real output files, clear errors on bad input."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from experiments import exploration as drv
from sensorcal_jax.exploration import (
    WorldMatcher,
    beam_search,
    evaluate,
    explore,
    make_strategy,
    plot_sweep,
    random_world,
    wilson_interval,
)


def _write(tmp_path, cfg, name="c.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(cfg))
    return str(p)


def _world_file(tmp_path, d, name="w.json"):
    p = tmp_path / name
    p.write_text(json.dumps(d))
    return str(p)


HOUSE = {
    "nodes": {"a": [0, 0], "b": [2, 0], "c": [2, 2], "d": [0, 2], "e": [1, 3], "f": [3, 1]},
    "edges": [["a", "b"], ["b", "c"], ["c", "d"], ["d", "a"], ["c", "e"], ["d", "e"], ["b", "f"]],
}


def test_single_run_writes_every_output(tmp_path):
    cfg = {
        "name": "tiny",
        "seed": 3,
        "trials": 3,
        "world": {"n_nodes": 8, "edge_ratio": 1.25},
        "strategy": {"name": "lbe", "p": 0.95},
        "search": {"n": 30},
    }
    out = tmp_path / "out"
    assert drv.main([_write(tmp_path, cfg), "--out", str(out), "--quiet"]) == 0
    for f in ("config.resolved.yaml", "summary.json", "hypotheses.json", "top_models.png"):
        assert (out / f).exists(), f
    s = json.loads((out / "summary.json").read_text())
    for k in ("solved", "true_rank", "coverage_step", "max_models", "runtime_s", "aggregate", "per_trial"):
        assert k in s, k
    assert s["max_models"] <= 30 and s["coverage_step"] == s["n_steps"]
    assert s["aggregate"]["n_trials"] == 3 and len(s["per_trial"]) == 3
    h = json.loads((out / "hypotheses.json").read_text())
    assert len(h["hypotheses"]) == s["n_models_final"]
    assert [x["n_vertices"] for x in h["hypotheses"]] == sorted(x["n_vertices"] for x in h["hypotheses"])
    assert any(x["isomorphic_to_world"] for x in h["hypotheses"]) == s["solved"]
    resolved = yaml.safe_load((out / "config.resolved.yaml").read_text())
    assert resolved["search"]["gamma"] == 1.05 and resolved["strategy"]["p"] == 0.95
    # the driver's numbers are the library's numbers for the same seeds
    w = random_world(8, 1.25, rng=np.random.default_rng([3, 8, 1250, 0]))
    ex = explore(w, make_strategy("lbe", 0.95), rng=np.random.default_rng([3, 8, 1250, 0, 1]))
    res = beam_search(*ex.trace, 30)
    assert ex.coverage_step == s["per_trial"][0]["coverage_step"]
    assert evaluate(res.models, WorldMatcher(w))[1] == s["per_trial"][0]["true_rank"]


def test_single_run_on_a_world_file_with_each_method(tmp_path):
    wf = _world_file(tmp_path, HOUSE)
    for method in ("beam", "dst", "unbounded", "doubling"):
        cfg = {
            "world": {"file": wf},
            "strategy": {"name": "bft"},
            "search": {"method": method, "n": 50},
            "output": {"plots": False},
        }
        out = tmp_path / method
        assert drv.main([_write(tmp_path, cfg, f"{method}.yaml"), "--out", str(out), "--quiet"]) == 0
        s = json.loads((out / "summary.json").read_text())
        assert s["world"]["n_nodes"] == 6 and s["world"]["n_edges"] == 7
        assert s["solved"] in (True, False)
        if method == "unbounded":
            assert s["solved"]  # the full tree always keeps the true map once the edges are covered
        if method == "doubling":
            assert s["search"]["method"] == "beam" and "doubling_attempts" in s


@pytest.mark.parametrize(
    "cfg, msg",
    [
        ({"strategi": {}}, "unknown key 'strategi'"),
        ({"search": {"beam": 3}}, "unknown key 'search.beam'"),
        ({"strategy": {"name": "dfs"}}, "strategy.name must be one of"),
        ({"strategy": {"name": "lbe", "p": 1.0}}, "strategy.p must be in (0, 1)"),
        ({"strategy": {"name": "lbe", "p": 0}}, "strategy.p must be in (0, 1)"),
        ({"strategy": {"name": "bft", "p": 0.5}}, "p applies to lbe only"),
        ({"search": {"method": "astar"}}, "search.method"),
        ({"search": {"n": 0}}, "search.n"),
        ({"run": {"until": "forever"}}, "run.until"),
        ({"trials": 0}, "trials"),
        ({"experiment": "race"}, "experiment must be one of"),
        ({"world": {"n_nodes": 1}}, "world.n_nodes"),
        ({"world": {"file": "missing.json"}}, "does not exist"),
        ({"world": {"file": "x.json", "n_nodes": 5}}, "world.file given together"),
        ({"experiment": "sweep"}, "sweep.values"),
        (
            {
                "experiment": "sweep",
                "sweep": {"values": [1.2], "panels": [{"n_nodes": 8, "strategies": ["bft", "lbfe"]}]},
            },
            "sweep.panels[0].strategies[1]",
        ),
        ({"experiment": "doubling", "sweep": {"values": [1.2]}}, "sweep.strategies"),
        ({"output": {"plot_trial": 5}}, "output.plot_trial"),
        ({"targets": {"weighted_not_worse_p": 0.05}}, "applies to experiment dst_vs_beam only"),
        (
            {"experiment": "dst_vs_beam", "sweep": {"values": [1.2]}, "targets": {"weighted_not_worse_p": 1.5}},
            "targets.weighted_not_worse_p must be a level in (0, 1)",
        ),
        ({"targets": {"not_reproduced": ["solved_fraction"]}}, "targets.not_reproduced must map"),
    ],
)
def test_runner_rejects_bad_configs(tmp_path, capsys, cfg, msg):
    rc = drv.main([_write(tmp_path, cfg), "--out", str(tmp_path / "o"), "--quiet"])
    assert rc == 2
    assert msg in capsys.readouterr().err


@pytest.mark.parametrize(
    "world, msg",
    [
        (
            {"nodes": {"a": [0, 0], "b": [1, 0], "c": [3, 3], "d": [4, 3]}, "edges": [["a", "b"], ["c", "d"]]},
            "not connected",
        ),
        ({"nodes": {"a": [0, 0], "b": [1, 0]}, "edges": [["a", "b"], ["a", "b"]]}, "not simple"),
        ({"nodes": {"a": [0, 0], "b": [1, 0]}, "edges": [["a", "b"], ["b", "b"]]}, "not simple"),
    ],
)
def test_runner_rejects_bad_worlds(tmp_path, capsys, world, msg):
    cfg = {"world": {"file": _world_file(tmp_path, world)}}
    assert drv.main([_write(tmp_path, cfg), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert msg in err and "world.file" in err


def test_small_sweep_and_tables_end_to_end(tmp_path):
    base = {"seed": 4, "trials": 2, "world": {"n_nodes": 7, "edge_ratio": 1.3}}
    runs = {
        "sweep": {
            "experiment": "sweep",
            "search": {"n": 10},
            "sweep": {
                "x": "edge_ratio",
                "values": [1.0, 1.3],
                "panels": [{"n_nodes": 7, "strategies": ["bft", {"name": "lbe", "p": 0.9}]}],
            },
            "targets": {"solved_min": [{"n_nodes": 7, "x": 1.0, "min": 0.0}]},
        },
        "sweep_n": {
            "experiment": "sweep",
            "sweep": {
                "x": "n",
                "values": [1, 8],
                "panels": [{"n_nodes": 7, "edge_ratio": 1.3, "strategies": ["bfet"]}],
            },
        },
        "dst_vs_beam": {
            "experiment": "dst_vs_beam",
            "strategy": {"name": "bft"},
            "sweep": {"values": [1.2]},
            "targets": {"weighted_ge_dst": True, "weighted_not_worse_p": 0.05},
        },
        "doubling": {
            "experiment": "doubling",
            "search": {"n_max": 64},
            "sweep": {"values": [1.3], "strategies": ["bft", "lbe"]},
        },
        "tree_growth": {
            "experiment": "tree_growth",
            "search": {"stop_at": 50},
            "run": {"max_steps": 2000},
            "sweep": {"strategies": ["bft", "bfet", {"name": "lbe", "p": 0.95}]},
        },
        "cover_time": {
            "experiment": "cover_time",
            "sweep": {"x": "n_nodes", "values": [6, 8], "strategies": ["bft", "lbe"]},
        },
    }
    figs = {
        "sweep": "sweep.png",
        "sweep_n": "sweep.png",
        "dst_vs_beam": "dst_vs_beam.png",
        "doubling": "doubling.png",
        "tree_growth": "model_sizes.png",
        "cover_time": "cover_time.png",
    }
    for name, extra in runs.items():
        cfg = dict(base, **extra)
        out = tmp_path / name
        assert drv.main([_write(tmp_path, cfg, f"{name}.yaml"), "--out", str(out), "--quiet"]) == 0, name
        s = json.loads((out / "summary.json").read_text())
        assert (out / figs[name]).exists() and (out / "config.resolved.yaml").exists()
        assert s["results"], name
        if name == "sweep":
            assert len(s["results"]) == 4 and all(r["trials"] == 2 for r in s["results"])
            assert all(c["pass"] for c in s["checks"].values())
        if name == "dst_vs_beam":
            r = s["results"][0]
            assert r["trials"] == 2 and r["dst_memory_mean"] >= 1
            assert "weighted_ge_dst_x1.2" in s["checks"]
            c = s["checks"]["weighted_not_worse_x1.2"]
            assert c["value"]["dst_only"] == r["dst_only"] and c["value"]["weighted_only"] == r["beam_only"]
            assert c["pass"] == (c["value"]["p"] >= 0.05)
        if name == "tree_growth":
            for r in s["results"]:
                if r["reached"]:
                    assert r["normalized_size_mean"] >= 1.0  # a model has >= the visited vertices
                else:
                    assert r["normalized_size_mean"] is None  # no trial reached stop_at: no mean to take


def test_not_reproduced_targets_keep_their_verdict_and_carry_the_reading(tmp_path, capsys):
    wf = _world_file(tmp_path, HOUSE)
    cfg = {
        "trials": 2,
        "world": {"file": wf},
        "strategy": {"name": "bft"},
        "search": {"n": 1},
        "output": {"plots": False},
        "targets": {
            "solved_min": 1.0,
            "runtime_max_s": 3600,
            "not_reproduced": {"solved_fraction": "why", "no_such_check": "typo"},
        },
    }
    out = tmp_path / "o"
    assert drv.main([_write(tmp_path, cfg), "--out", str(out)]) == 0
    ch = json.loads((out / "summary.json").read_text())["checks"]
    frac = ch["solved_fraction"]["value"]
    assert ch["solved_fraction"]["pass"] == (frac >= 1.0) == ch["solved_fraction"]["reproduced"]
    assert ch["solved_fraction"]["reading"] == "why"
    assert "reading" not in ch["runtime_s"] and ch["runtime_s"]["pass"]
    assert ch["no_such_check"]["pass"] is False and "no_such_check" in ch["no_such_check"]["target"]
    assert "reported as not reproduced: why" in capsys.readouterr().out


def test_workers_give_the_same_numbers(tmp_path):
    cfg = {
        "seed": 9,
        "trials": 4,
        "experiment": "sweep",
        "search": {"n": 10},
        "sweep": {"values": [1.4], "panels": [{"n_nodes": 7, "strategies": ["bft", "lbe"]}]},
        "output": {"plots": False},
    }
    p = _write(tmp_path, cfg)
    assert drv.main([p, "--out", str(tmp_path / "a"), "--quiet"]) == 0
    assert drv.main([p, "--out", str(tmp_path / "b"), "--quiet", "--workers", "2"]) == 0
    a = json.loads((tmp_path / "a" / "summary.json").read_text())["results"]
    b = json.loads((tmp_path / "b" / "summary.json").read_text())["results"]
    strip = lambda rows: [{k: v for k, v in r.items() if "runtime" not in k} for r in rows]
    assert strip(a) == strip(b)


def test_cli_entry_point_help():
    r = subprocess.run([sys.executable, "-m", "experiments.exploration", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "config" in r.stdout


def test_shipped_configs_resolve():
    root = Path(__file__).resolve().parent.parent  # the repository: the shipped configs, from any directory
    paths = sorted(root.glob("configs/exploration/*.yaml"))
    assert len(paths) >= 8, root
    for path in paths:
        drv.resolve_config(yaml.safe_load(open(path)))


def test_sweep_plot_with_all_or_nothing_fractions(tmp_path):
    """Wilson bounds at 0/n and n/n round just inside [0, 1]; the error bars must still be non-negative."""
    rows = []
    for k, x in [(20, 1.2), (0, 1.4), (19, 1.6)]:
        rows.append(
            {
                "panel": 0,
                "n_nodes": 10,
                "strategy": "BFT",
                "x": x,
                "edge_ratio": x,
                "n": 100,
                "fraction": k / 20,
                "ci95": wilson_interval(k, 20),
            }
        )
    lo, hi = wilson_interval(20, 20)
    assert 0.8 < lo < 1.0 and hi <= 1.0
    plot_sweep(rows, str(tmp_path / "s.png"), x="edge_ratio", n=100, trials=20)
    assert (tmp_path / "s.png").exists()
