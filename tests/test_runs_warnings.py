"""Issue 29 point 4: every warning a run computes reaches the user once, in one line, in single runs and in sweeps
(a per-point flag column and a count in the sweep's closing lines); --quiet keeps warnings."""

import csv
import json
import warnings

import numpy as np
import yaml
from test_hygiene_localization import TINY as PSLP_TINY
from test_load_run import ROBOT_TINY

from sensorcal_jax.runs.cli import Driver
from sensorcal_jax.runs.folder import write_run_folder
from sensorcal_jax.runs.warn import add_warning, sweep_lines, warning_columns


def _resolve(raw):
    from sensorcal_jax.runs.config import merge_defaults

    return merge_defaults(raw, {"name": None, "seed": 0, "level": 1.0})


def _run(cfg, out, progress=True):
    """A small driver of its own: a computed warning (its value is the config's level) and the same library
    UserWarning twice (the message spread over two lines)."""
    write_run_folder(out, config=cfg)
    summary = {"level": cfg["level"], "config_name": cfg["name"]}
    if cfg["level"] > 1.5:
        add_warning(summary, "level", f"level {cfg['level']} > 1.5: too high", cfg["level"])
    for _ in range(2):
        warnings.warn("nodes [3]\n  have no reading", UserWarning, stacklevel=1)
    write_run_folder(out, summary=summary)
    return summary


DRIVER = Driver("tests.test_runs_warnings", None, "configs/", _resolve, _run, lambda s, out: print(f"wrote {out}"))


def _yaml(path, cfg):
    path.write_text(yaml.safe_dump(cfg))
    return str(path)


def test_a_single_run_prints_each_warning_once_on_one_line_and_keeps_them(tmp_path, capsys):
    cfg = _yaml(tmp_path / "c.yaml", {"level": 2.0})
    with warnings.catch_warnings(record=True) as leaked:
        warnings.simplefilter("always")
        assert DRIVER.main([cfg, "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert not [w for w in leaked if issubclass(w.category, UserWarning)]  # caught, not shown with a source line
    out = capsys.readouterr()
    assert out.err.splitlines() == ["warning: level 2.0 > 1.5: too high", "warning: nodes [3] have no reading"]
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["warnings"] == [
        {"kind": "level", "message": "level 2.0 > 1.5: too high", "value": 2.0},
        {"kind": "UserWarning", "message": "nodes [3] have no reading"},
    ]
    # the Python entry: the same summary, the same lines
    summary = DRIVER(cfg, out=str(tmp_path / "py"))
    assert summary["warnings"] == s["warnings"]
    assert capsys.readouterr().err.count("warning: ") == 2


def test_a_sweep_flags_each_point_and_counts_the_points_per_kind(tmp_path, capsys):
    cfg = _yaml(tmp_path / "s.yaml", {"sweep": {"grid": {"level": [1.0, 2.0, 3.0]}}})
    assert DRIVER.main([cfg, "--out", str(tmp_path / "sw"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "warnings: 3 of 3 point(s) warned (points.csv columns n_warnings, warnings)" in out
    assert "  level: 2 point(s), values 2 to 3; e.g. " in out and "  UserWarning: 3 point(s); e.g. " in out
    assert "warning: " not in out  # no point's warnings one by one
    with open(tmp_path / "sw" / "points.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["level"], r["n_warnings"], r["warnings"]) for r in rows] == [
        ("1.0", "1", "UserWarning"),
        ("2.0", "2", "level;UserWarning"),
        ("3.0", "2", "level;UserWarning"),
    ]
    rec = json.loads((tmp_path / "sw" / rows[2]["point"] / "point.json").read_text())
    assert [w["kind"] for w in rec["warnings"]] == ["level", "UserWarning"]
    # a rerun finds every point done and counts the same warnings from the records
    assert DRIVER.main([cfg, "--out", str(tmp_path / "sw"), "--quiet"]) == 0
    assert "warnings: 3 of 3 point(s) warned" in capsys.readouterr().out


def test_sweep_lines_and_columns_of_points_without_warnings():
    assert warning_columns({}) == {"n_warnings": 0, "warnings": None}
    assert sweep_lines([{"status": "ok", "point": "a", "warnings": []}, {"status": "failed", "point": "b"}]) == []
    nan = {"kind": "r", "message": "m", "value": float("nan")}
    assert sweep_lines([{"status": "ok", "point": "a", "warnings": [nan]}])[1] == "  r: 1 point(s); e.g. a: m"


def test_pslp_sweep_counts_the_r_hat_and_the_unconnected_warnings(tmp_path, capsys):
    """A real driver: two pslp points on a network with a node that reads nothing (allow_unconnected), 6
    particles: every point carries the library's UserWarning, and the R-hat warning where its R-hat says so."""
    from experiments import pslp
    from sensorcal_jax.io.ranges import save_ranges
    from sensorcal_jax.sim import simulate_range_network

    data = simulate_range_network(seed=4, n_sensors=4, n_beacons=3, directional=False)
    data["ranges"][5, :] = data["ranges"][:, 5] = np.nan
    save_ranges(tmp_path / "r.npz", data)
    cfg = {
        "data": {"file": str(tmp_path / "r.npz")},
        "algorithm": dict(PSLP_TINY, allow_unconnected=True),
        "output": {"plots": False},
        "sweep": {"seeds": 2},  # one shape: compiled once
    }
    assert pslp.main([_yaml(tmp_path / "c.yaml", cfg), "--out", str(tmp_path / "sw"), "--quiet"]) == 0
    out = capsys.readouterr().out
    with open(tmp_path / "sw" / "points.csv") as f:
        rows = list(csv.DictReader(f))
    high = [float(r["max_split_rhat"]) for r in rows if not float(r["max_split_rhat"]) <= pslp.RHAT_WARN]
    for r in rows:
        kinds = r["warnings"].split(";")
        assert "UserWarning" in kinds and ("max_split_rhat" in kinds) == (not float(r["max_split_rhat"]) <= 1.1)
        assert int(r["n_warnings"]) == len(kinds)
    assert "warnings: 2 of 2 point(s) warned" in out and "  UserWarning: 2 point(s); e.g. " in out
    if high:
        assert f"  max_split_rhat: {len(high)} point(s), values {min(high):.3g} to {max(high):.3g}; e.g." in out


def test_robot_quiet_keeps_the_not_converged_warning(tmp_path, capsys):
    from experiments import robot

    # no baselines: the warning is the sampler's (an RBPF run would compile a filter this test never reads)
    cfg = dict(
        ROBOT_TINY,
        algorithm=dict(ROBOT_TINY["algorithm"], threshold=1.0001, max_draws=20),
        baselines=dict(ROBOT_TINY["baselines"], rbpf={"particles": []}),
    )
    assert robot.main([_yaml(tmp_path / "r.yaml", cfg), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "NOT converged" in line]
    assert len(lines) == 1 and lines[0].startswith("warning: trial 0: NOT converged: psrf ")
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["converged"] is False and [w["kind"] for w in s["warnings"]] == ["not_converged"]
