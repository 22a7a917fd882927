"""The PSLP driver's new data and output keys: anchor layouts, the sparse form, thinned posterior.nc."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr
import yaml

from experiments import pslp
from sensorcal_jax.runs.config import ConfigError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = {
    "n_particles": 4,
    "sweeps_per_stage": 10,
    "final_sweeps": 10,
    "n_draws": 6,
    "thin": 1,
    "tune_windows": 1,
    "tune_window_sweeps": 5,
}


@pytest.mark.parametrize(
    "data, key",
    [
        ({"anchor_layout": "ring"}, "data.anchor_layout"),
        ({"anchor_fraction": 1.5}, "data.anchor_fraction"),
        ({"anchor_fraction": True}, "data.anchor_fraction"),
        ({"anchor_fraction": "2%"}, "data.anchor_fraction"),
        ({"format": "coo"}, "data.format"),
        ({"anchor_layout": 3}, "data.anchor_layout"),
    ],
)
def test_bad_data_keys_are_named(data, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        pslp.resolve_config({"data": data})


@pytest.mark.parametrize("value", [0, -2, 1.5, True, "10"])
def test_bad_posterior_draws_is_named(value):
    with pytest.raises(ConfigError, match=r"output\.posterior_draws"):
        pslp.resolve_config({"output": {"posterior_draws": value}})


def test_simulator_keys_reach_the_simulator():
    cfg = pslp.resolve_config(
        {
            "data": {
                "n_sensors": 50,
                "sensing_range": 30.0,
                "anchor_layout": "random",
                "anchor_fraction": 0.1,
                "format": "sparse",
            },
            "trials": 2,
        }
    )
    probs = pslp._problems(cfg, None)
    assert len(probs) == 2 and all(p.is_sparse and p.anchors.size == 5 for p in probs)
    assert not np.array_equal(probs[0].anchor_positions, probs[1].anchor_positions)  # seeded per trial
    dense = pslp._problems(pslp.resolve_config({"data": {"n_sensors": 50}}), None)[0]
    assert not dense.is_sparse and dense.anchors.size == 4  # the defaults: the thesis network, unchanged


@pytest.mark.slow
def test_cli_grid_anchors_sparse_data_thinned_posterior(tmp_path):
    cfg = {
        "data": {
            "n_sensors": 24,
            "area": 60.0,
            "sensing_range": 35.0,
            "anchor_layout": "grid",
            "anchor_fraction": 0.17,
            "format": "sparse",
        },
        "algorithm": TINY,
        "output": {"plots": False, "ideal": False, "posterior_draws": 2},
    }
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "o"
    p = subprocess.run(
        [sys.executable, "-m", "experiments.pslp", str(path), "--out", str(out), "--quiet"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["data_form"] == "sparse" and s["n_readings"] > 0 and s["n_nodes"] == 24 + 4  # round(0.17 x 24) = 4
    assert s["n_draws"] == 6 and np.isfinite(s["crlb_rmse"])
    with (
        xr.open_dataset(out / "posterior.nc", group="posterior") as post,
        xr.open_dataset(out / "posterior.nc", group="constant_data") as c,
    ):
        assert post.position.shape[1] == 2 and post.attrs["thin_step"] == 3 and post.attrs["draws_total"] == 6
        np.testing.assert_allclose(c.posterior_mean.values, np.array(s["posterior_mean"]))
        ap = c.anchor_positions.values[:4]
        np.testing.assert_allclose(np.sort(np.unique(ap[:, 0])), [15.0, 45.0])  # a 2 x 2 grid over 60 x 60
