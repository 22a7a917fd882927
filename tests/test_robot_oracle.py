"""experiments.robot_oracle: residuals with the sensors pinned at the truth (needs GTSAM)."""

import json

import numpy as np
import pytest

pytest.importorskip("gtsam")

from mrclam_data import MRCLAM, needs_mrclam

from experiments import robot_oracle
from sensorcal_jax.sim.robot import simulate_robot


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_white_noise_simulation_passes_the_oracle_check(seed):
    """On data from the model itself (low noise, where GTSAM's map is a good start) the per-sensor residual means
    sit within a few standard errors of 0 (each a t statistic; only sensors with >= 10 sightings, where |t| > 4.5
    has probability < 2e-3) and the odometry stretches stay near 1."""
    log = simulate_robot(
        n_sensors=5, n_steps=80, noise="low", kind="range_bearing", area=10.0, seed=seed, visit_radius=2.0
    )
    from dataclasses import replace

    slip = replace(log.noise, odo_slip_p=0.2, odo_slip_k=10.0)
    r = robot_oracle.oracle_residuals(log, log.noise, chunk=20, alternatives={"slip": slip})
    assert r["solve_ok"]
    # white data: no step is many sds off, so the mixture mostly pays its log(1 - p) per component
    o = r["odometry_steps"]
    assert o["translation"]["max"] < 5 and o["heading"]["max"] < 5 and o["slip_steps_over_half"] <= 2
    assert o["odometry_loglik"]["slip"] < o["odometry_loglik"]["white"]
    assert len(r["per_sensor"]) == log.n_sensors and len(r["odometry_chunks"]) == 4
    zs = [abs(s[k]) for s in r["per_sensor"] if s["sightings"] >= 10 for k in ("range_z", "bearing_z")]
    assert zs and max(zs) < 4.5, zs
    ratios = [c["translation_ratio"] for c in r["odometry_chunks"]]
    assert all(0.8 < x < 1.2 for x in ratios), ratios
    assert r["gtsam_gls_chi2"] >= 0 and r["chi2_dof"] == 2 * log.n_sensors - 3


@needs_mrclam
def test_cli_on_mrclam_writes_json_and_refuses_bad_chunk(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"data:\n  mrclam: {{path: {MRCLAM}, robot: 3, max_sightings: 150}}\n")
    assert robot_oracle.main([str(cfg), "--out", str(tmp_path / "o"), "--odometry-slip", "0.02,10"]) == 0
    doc = json.loads((tmp_path / "o" / "oracle.json").read_text())
    row = doc["trials"][0]
    steps = row["odometry_steps"]
    assert set(steps["odometry_loglik"]) == {"white", "slip 0.02,10"}
    assert 0 <= steps["slip 0.02,10_max_slip_probability"] <= 1 and steps["translation"]["rms"] > 0
    assert (
        row["solve_ok"]
        and row["per_sensor"]
        and all(np.isfinite(c["translation_ratio"]) for c in row["odometry_chunks"])
    )
    assert robot_oracle.main([str(cfg), "--chunk", "0"]) == 2
    assert "--chunk" in capsys.readouterr().err
