"""experiments.topology end to end: the quick config, an events file round trip, bad input exits."""

import json
import os

import numpy as np
import pytest
import yaml

from experiments import topology
from sensorcal_jax.topology import THRESHOLD, TopologyResult

HERE = os.path.dirname(os.path.abspath(__file__))
QUICK = os.path.join(HERE, "..", "configs", "topology", "quick.yaml")


def _write(tmp_path, cfg, name="c.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(cfg))
    return str(p)


def _check_topology(t, n_sensors):
    # the simulator's sensors are "0".."5"; an events file's labels come back in natural order, the same
    assert t["sensors"] == [str(i) for i in range(n_sensors)]
    A = np.array(t["transition_matrix"])
    assert A.shape == (n_sensors + 1, n_sensors + 1)  # source/sink last
    assert np.all(A >= 0)
    np.testing.assert_allclose(A.sum(1), 1.0, atol=1e-5)
    assert np.array(t["delay_mean"]).shape == np.array(t["delay_sd"]).shape == (n_sensors, n_sensors)
    assert t["threshold"] == THRESHOLD
    # the edges are exactly the sensor pairs above the threshold, in row-major order
    want = [[t["sensors"][i], t["sensors"][j]] for i, j in zip(*np.nonzero(A[:-1, :-1] > THRESHOLD))]
    assert t["edges"] == want and want, "no edge inferred"
    assert t["n_agents"] >= 1 and isinstance(t["ln_ssl"], float)
    assert 0.0 <= t["data_ratio"] <= 1.0


def test_quick_config_writes_every_output(tmp_path):
    out = tmp_path / "out"
    assert topology.main([QUICK, "--out", str(out), "--no-plots", "--quiet"]) == 0
    for f in ("config.resolved.yaml", "topology.json", "result.npz", "summary.json"):
        assert (out / f).exists(), f
    assert not (out / "topology.png").exists()
    t = json.loads((out / "topology.json").read_text())
    _check_topology(t, 6)
    assert t["hamming_per_edge"] == t["hamming_edges"] / t["n_true_edges"] and t["err_a"] >= 0
    assert "q_simp" not in t  # N and ln SSL given: Level One only
    # the saved result loads back as trial 0's result
    res = TopologyResult.load(out)
    assert res.record() == {k: t[k] for k in res.record()}
    assert res.n_chains == 2 and res.samples.shape == (10, t["n_observations"], 2)
    s = json.loads((out / "summary.json").read_text())
    assert s["trials"] == 2 and len(s["per_trial"]) == 2
    agg = s["aggregate"]
    for k in ("perfect_fraction", "mean_hamming_per_edge", "max_hamming_per_edge", "mean_err_a", "runtime_s"):
        assert k in agg, k
    assert agg["perfect_fraction"] == np.mean([r["hamming_per_edge"] == 0 for r in s["per_trial"]])
    assert agg["max_edge_rhat"] == max(r["max_edge_rhat"] for r in s["per_trial"])
    resolved = yaml.safe_load((out / "config.resolved.yaml").read_text())
    assert resolved["inference"]["n_agents"] == 2 and resolved["output"]["plots"] is False


def test_plots_are_written(tmp_path):
    cfg = yaml.safe_load(open(QUICK))
    cfg["trials"] = 1
    out = tmp_path / "o"
    assert topology.main([_write(tmp_path, cfg), "--out", str(out), "--quiet"]) == 0
    for f in ("topology.png", "delays.png"):
        assert (out / f).stat().st_size > 1000, f


def test_events_file_round_trip_and_targets(tmp_path):
    from sensorcal_jax.io.events import save_events
    from sensorcal_jax.topology import as_events

    events, graph, _ = topology._world(topology.resolve_config(yaml.safe_load(open(QUICK))), 0)
    path = tmp_path / "events.csv"
    save_events(path, as_events(events))
    cfg = yaml.safe_load(open(QUICK))
    cfg["trials"] = 1
    cfg["data"] = {"file": str(path)}
    out = tmp_path / "o"
    assert topology.main([_write(tmp_path, cfg), "--out", str(out), "--no-plots", "--quiet"]) == 0
    t = json.loads((out / "topology.json").read_text())
    _check_topology(t, 6)
    assert t["n_observations"] == len(events)
    assert "hamming_per_edge" not in t  # no truth in a file


def test_checks_against_targets(tmp_path):
    cfg = yaml.safe_load(open(QUICK))
    cfg["trials"] = 1
    cfg["targets"] = {"perfect_fraction_min": 0.0, "worst_hamming_max": 1.0e9, "mean_err_a_max": -1.0}
    out = tmp_path / "o"
    assert topology.main([_write(tmp_path, cfg), "--out", str(out), "--no-plots", "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    agg, checks = s["aggregate"], s["checks"]
    assert set(checks) == {"perfect_fraction", "worst_hamming", "mean_err_a"}
    assert checks["perfect_fraction"] == {"value": agg["perfect_fraction"], "target": ">= 0.0", "pass": True}
    assert checks["worst_hamming"]["value"] == agg["max_hamming_per_edge"] and checks["worst_hamming"]["pass"]
    assert checks["mean_err_a"]["value"] == agg["mean_err_a"]
    assert checks["mean_err_a"]["pass"] is False  # Err_A >= 0 never meets a negative target


def test_reference_run_and_baselines_are_scored_per_trial(tmp_path):
    """Fig. 3.14 / 3.16 machinery: the SSL = 0 reference run and both baselines beside the main run."""
    cfg = yaml.safe_load(open(QUICK))
    cfg["trials"] = 1
    cfg["data"]["systematic_noise"] = 0.15
    cfg["inference"].update({"ln_ssl": -6.0, "reference_ln_ssl": float("-inf")})
    cfg["baselines"] = ["ellis", "mpz"]
    cfg["targets"] = {"delay_mse_ratio_max": 0.1, "ellis_never_better": True}
    out = tmp_path / "o"
    assert topology.main([_write(tmp_path, cfg), "--out", str(out), "--no-plots", "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    t0, agg = s["per_trial"][0], s["aggregate"]
    ref = t0["reference"]
    assert ref["ln_ssl"] == float("-inf") and ref["data_ratio"] == 1.0  # SSL = 0: nothing rejected
    assert t0["data_ratio"] < 1.0  # the delayed transitions go through the source/sink
    # the delayed transitions bias the SSL = 0 delay fit; the mixture discards them
    assert ref["delay_mse"] > 10 * t0["delay_mse"]
    assert agg["delay_mse_ratio"] == pytest.approx(t0["delay_mse"] / ref["delay_mse"])
    assert s["checks"]["delay_mse_ratio"]["pass"] is True
    for name in ("ellis", "mpz"):
        b = t0["baselines"][name]
        assert 0.0 <= b["hamming_per_edge"] <= 1.0 and b["err_a"] >= 0 and b["n_edges"] > 0
        assert agg[f"{name}_mean_hamming_per_edge"] == pytest.approx(b["hamming_per_edge"])
        assert agg[f"trials_worse_than_{name}"] == int(t0["hamming_per_edge"] > b["hamming_per_edge"])
    assert s["checks"]["ellis_never_better"]["value"] == agg["trials_worse_than_ellis"]
    # the thesis-style figures from this run directory
    from experiments import plot_topology

    for fig in ("fig3_8", "fig3_14"):
        png = tmp_path / f"{fig}.png"
        assert plot_topology.main([fig, str(out), "--out", str(png)]) == 0
        assert png.stat().st_size > 1000
    with pytest.raises(SystemExit, match="does not exist"):
        plot_topology.main(["fig3_8", str(tmp_path / "nowhere"), "--out", str(tmp_path / "x.png")])


def test_level_two_grid_is_scored_against_the_truth(tmp_path):
    cfg = yaml.safe_load(open(QUICK))
    cfg["trials"] = 1
    cfg["inference"].update(
        {"n_agents": None, "ln_ssl": None, "n_agents_grid": [1, 2], "ln_ssl_grid": [-8, -4], "max_iter": 4}
    )
    cfg["targets"] = {"n_agents_correct_min": 0.0, "selected_err_a_rank_max": 1.0}
    out = tmp_path / "o"
    assert topology.main([_write(tmp_path, cfg), "--out", str(out), "--no-plots", "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    t0 = s["per_trial"][0]
    lt = t0["level_two_truth"]
    err = np.array(lt["err_a_grid"])
    assert err.shape == (2, 2) and np.array(lt["hamming_grid"]).shape == (2, 2)
    i, j = [1, 2].index(t0["n_agents"]), [-8.0, -4.0].index(t0["ln_ssl"])
    assert t0["err_a"] == pytest.approx(err[i, j])  # the selected cell is the reported solution
    assert lt["selected_err_a_rank"] == pytest.approx((1 + np.sum(err < err[i, j])) / 4)
    assert lt["alt_reading"]["sensors_only"] is False and lt["alt_reading"]["n_agents"] in (1, 2)
    assert s["aggregate"]["n_agents_correct_fraction"] == float(t0["n_agents"] == 2)
    assert set(s["checks"]) == {"n_agents_correct", "selected_err_a_rank"}


@pytest.mark.parametrize(
    "cfg, msg",
    [
        ({"baselines": ["ellis", "foo"]}, "baselines must be a list"),
        ({"ellis": {"weight": -1.0}}, "ellis.weight must be"),
        ({"ellis": {"bins": 50}, "baselines": ["ellis"]}, "ellis.bins needs ellis.window_factor"),
        ({"inference": {"reference_ln_ssl": -1.0}}, "reference_ln_ssl needs"),
        ({"inference": {"n_agents": 2, "ln_ssl": -5.0, "reference_ln_ssl": "x"}}, "reference_ln_ssl must be"),
        ({"inferense": {}}, "unknown key 'inferense'"),
        ({"inference": {"n_agent": 3}}, "unknown key 'inference.n_agent'"),
        ({"data": {"file": "missing.csv"}}, "does not exist"),
        ({"data": {"file": "x.csv", "n_nodes": 5}}, "data.file given together"),
        ({"trials": 0}, "trials"),
    ],
)
def test_bad_configs_exit_2(tmp_path, capsys, cfg, msg):
    rc = topology.main([_write(tmp_path, cfg), "--out", str(tmp_path / "o"), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and msg in err


def test_bad_events_files_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("time,sensor\n1.0,a\nnot-a-number,b\n")
    assert topology.main([_write(tmp_path, {"data": {"file": str(bad)}}), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "not a number" in capsys.readouterr().err
    few = tmp_path / "few.csv"
    few.write_text("time,sensor\n1.0,a\n2.0,b\n3.0,a\n")
    cfg = {"data": {"file": str(few)}, "inference": {"n_agents": 5, "ln_ssl": -10.0, "max_iter": 2}}
    assert topology.main([_write(tmp_path, cfg, "few.yaml"), "--out", str(tmp_path / "o2"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "n_agents" in err


@pytest.mark.slow
def test_table3_1_script_writes_its_table(tmp_path):
    from experiments import table3_1

    out = tmp_path / "t"
    assert table3_1.main(["--out", str(out), "--graphs", "1", "--k", "3", "--agents", "2"]) == 0
    rows = json.loads((out / "table3_1.json").read_text())["rows"]
    assert len(rows) == 1 and rows[0]["K"] == 3 and rows[0]["n_agents"] == 2
    # total samples counts every sweep: at least K per EM iteration
    assert rows[0]["total_samples"] >= 3 * rows[0]["iterations"]
    assert (out / "N2_K3" / "summary.json").exists()
