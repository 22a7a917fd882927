"""experiments.scale_oracle: one network of a pslp config from the truth (the large-network runs' oracle)."""

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "experiments.scale_oracle", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_a_trial_outside_the_config_is_named():
    r = _cli("configs/pslp/quick.yaml", "--trial", "7")
    assert r.returncode == 2 and "--trial 7" in r.stderr and "trials 0..2" in r.stderr  # quick.yaml: 3 trials


@pytest.mark.slow
def test_oracle_run_writes_its_scores(tmp_path):
    out = tmp_path / "o.json"
    r = _cli("configs/pslp/quick.yaml", "--trial", "0", "--out", out)
    assert r.returncode == 0, r.stderr
    s = json.loads(out.read_text())
    assert s["start"] == "truth" and s["trial"] == 0 and 0 <= s["coverage_90"] <= 1
    assert s["rmse_over_crlb"] == pytest.approx(s["rmse"] / s["crlb_rmse"])
