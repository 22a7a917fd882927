"""The experiment runner end to end: real config files, real output files on disk."""

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import yaml
from summary_keys import RANGE_SUMMARY_KEYS
from test_load_run import PSLP_TINY

from experiments import pslp
from sensorcal_jax.io.ranges import save_ranges
from sensorcal_jax.sim import simulate_range_network

ROOT = Path(__file__).resolve().parent.parent  # the repository: the shipped configs, from any directory

TINY = {
    "name": "tiny",
    "seed": 2,
    "trials": 2,
    "data": {"n_sensors": 6, "n_beacons": 4},
    "algorithm": {
        "n_particles": 6,
        "sensors_per_iteration": 3,
        "sweeps_per_stage": 60,
        "final_sweeps": 30,
        "n_draws": 4,
        "thin": 2,
    },
    "targets": {"mean_error_max": 50.0},
}


def _write(tmp_path, cfg, name="c.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(cfg))
    return str(p)


def test_runner_writes_every_output(tmp_path):
    out = tmp_path / "out"
    rc = pslp.main([_write(tmp_path, TINY), "--out", str(out), "--quiet"])
    assert rc == 0
    for f in ("config.resolved.yaml", "summary.json", "posterior.nc", "fig6_1.png", "posterior.png", "fig6_3.png"):
        assert (out / f).exists(), f
    s = json.loads((out / "summary.json").read_text())
    for k in RANGE_SUMMARY_KEYS:
        assert k in s, k
    assert np.array(s["posterior_mean"]).shape == (10, 2)
    assert np.array(s["posterior_cov"]).shape == (10, 2, 2)
    assert s["aggregate"]["n_trials"] == 2 and len(s["per_trial"]) == 2
    assert s["checks"]["mean_error"]["pass"] is True
    resolved = yaml.safe_load((out / "config.resolved.yaml").read_text())
    assert resolved["algorithm"]["n_particles"] == 6 and resolved["algorithm"]["target_accept"] == 0.44
    ds = xr.open_dataset(out / "posterior.nc", group="posterior")
    assert ds["position"].shape == (6, 4, 10, 2)


def test_runner_reads_a_data_file(tmp_path):
    # tests/test_load_run.py's PSLP_TINY run on a file of its shape (8 sensors, 4 beacons): the programs that run
    # compiled serve this one (about 14 s of CPU to compile, 0.5 s to run)
    data = simulate_range_network(seed=9, n_sensors=8, n_beacons=4)
    save_ranges(tmp_path / "net.npz", data)
    cfg = {"data": {"file": str(tmp_path / "net.npz")}, "output": {"plots": False}}
    sets = [a for k, a in zip(PSLP_TINY, PSLP_TINY[1:]) if k == "--set" and not a.startswith("data.")]
    out = tmp_path / "o"
    assert (
        pslp.main([_write(tmp_path, cfg), "--out", str(out), *(x for a in sets for x in ("--set", a)), "--quiet"]) == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert s["n_nodes"] == 12 and "mean_error" in s  # the file carried the truth


@pytest.mark.parametrize(
    "cfg, msg",
    [
        ({"algoritm": {}}, "unknown key 'algoritm'"),
        ({"algorithm": {"n_particle": 3}}, "unknown key 'algorithm.n_particle'"),
        ({"algorithm": {"name": "gibbs"}}, "algorithm"),
        ({"measurement": {"kind": "laplace"}}, "measurement"),
        ({"data": {"file": "x.npz", "n_sensors": 5}}, "data.file given together"),
        ({"data": {"file": "missing.npz"}}, "does not exist"),
        ({"trials": 0}, "trials"),
        ({"output": {"ideal": "yes"}}, "output.ideal"),
        ({"algorithm": {"p_trilat": 1.5}}, "p_trilat"),
        ({"algorithm": {"p_rotate": 0.5, "p_reflect": 0.3, "p_trilat": 0.3}}, "p_trilat must be < 1"),
        ({"targets": {"worst_lt5_ideal_sd": -1}}, "targets.worst_lt5_ideal_sd must be a number >= 0"),
        ({"targets": {"worst_lt5_ideal_sd": True}}, "targets.worst_lt5_ideal_sd must be a number >= 0"),
        ({"targets": {"worst_lt5_ideal_sd": 2}, "output": {"ideal": False}}, "needs output.ideal: true"),
    ],
)
def test_runner_rejects_bad_configs(tmp_path, capsys, cfg, msg):
    rc = pslp.main([_write(tmp_path, cfg), "--out", str(tmp_path / "o"), "--quiet"])
    assert rc == 2
    assert msg in capsys.readouterr().err


def test_runner_rejects_a_malformed_data_file(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    np.savez(bad, ranges=np.ones((3, 4)), anchors=np.array([0]), anchor_positions=np.zeros((1, 2)))
    rc = pslp.main([_write(tmp_path, {"data": {"file": str(bad)}}), "--out", str(tmp_path / "o"), "--quiet"])
    assert rc == 2
    assert "ranges" in capsys.readouterr().err


def test_cli_entry_point_help():
    r = subprocess.run([sys.executable, "-m", "experiments.pslp", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "config" in r.stdout


def test_shipped_configs_resolve():
    """Every shipped config passes validation (without running it)."""
    paths = sorted(ROOT.glob("configs/pslp/*.yaml"))
    assert paths, ROOT
    for path in paths:
        cfg = pslp.resolve_config(yaml.safe_load(open(path)))
        pslp._settings(cfg)
        pslp._model(cfg)


def test_shipped_configs_pass_their_own_data_checks():
    """Every shipped config's simulated networks pass the localizer's data checks (three non-collinear beacons,
    every node linked to one, or allow_unconnected said): a config the checks refuse would stop at its first
    network (fig6_2.yaml did, after the checks arrived, at range 30)."""
    from sensorcal_jax.localization.range.prepare import check_anchoring

    paths = sorted(ROOT.glob("configs/pslp/*.yaml"))
    assert paths, ROOT
    for path in paths:
        cfg = pslp.resolve_config(yaml.safe_load(open(path)))
        if pslp._pslp_rss.source(cfg) is not None:  # RSS configs: test_shipped_rss_configs_load
            continue
        settings = pslp._settings(cfg)
        for prob in pslp._problems(cfg, settings.frame):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # allow_unconnected warns; it must not raise
                check_anchoring(prob, settings)


def test_shipped_rss_configs_load():
    """The RSS configs name their data: utah44.yaml loads the shared campaign (where present), rss_sim.yaml
    simulates its networks, rss.yaml names a folder the user sets (data.rss.folder)."""
    from experiments import _pslp_rss

    for name, src in (("utah44", "utah44"), ("rss_sim", "rss_sim"), ("rss", "rss")):
        cfg = pslp.resolve_config(yaml.safe_load(open(ROOT / "configs" / "pslp" / f"{name}.yaml")))
        assert _pslp_rss.source(cfg) == src
        _pslp_rss.rss_settings(cfg)
    cfg = pslp.resolve_config(yaml.safe_load(open(ROOT / "configs" / "pslp" / "rss_sim.yaml")))
    cfg["trials"] = 1
    (p,) = _pslp_rss.problems(cfg)
    assert p.n_nodes == 44 and p.n_anchors == 4 and p.truth is not None
    utah = ROOT.parent / "shared" / "data" / "utah44"
    if utah.is_dir():
        cfg = pslp.resolve_config({"data": {"utah44": {"path": str(utah)}}})
        (p,) = _pslp_rss.problems(cfg)
        assert p.n_nodes == 44 and p.n_readings == 44 * 43


@pytest.mark.parametrize("fraction, passes", [(0.80, True), (0.75, True), (0.7499, False), (0.60, False)])
def test_worst_sensor_target_is_relative_to_the_exact_sampler(fraction, passes):
    """Fig. 6.3's decided target: worst < 5 share >= exact-sampler expectation - k sd on the same networks."""
    cfg = pslp.resolve_config({"targets": {"worst_lt5_ideal_sd": 2}})
    agg = {"worst_lt5_fraction": fraction, "ideal_worst_lt5_expected": 0.875, "ideal_worst_lt5_sd": 0.0625}
    c = pslp._checks(cfg, agg)["worst_lt5_vs_exact_sampler"]
    assert c["pass"] is passes and c["value"] == fraction
    assert "0.7500" in c["target"]  # 0.875 - 2 * 0.0625, exact in binary


def test_worst_sensor_target_fails_without_a_reference():
    cfg = pslp.resolve_config({"targets": {"worst_lt5_ideal_sd": 2}})
    c = pslp._checks(cfg, {"worst_lt5_fraction": 1.0})["worst_lt5_vs_exact_sampler"]
    assert c["pass"] is False and "not available" in c["target"]
