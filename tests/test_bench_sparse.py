"""experiments.bench_sparse: the CLI refuses bad sizes; a tiny run writes every step's timing (slow)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_bad_sizes_are_refused():
    from experiments import bench_sparse

    with pytest.raises(SystemExit) as e:
        bench_sparse.main(["--sizes", "5"])
    assert e.value.code == 2


@pytest.mark.slow
def test_tiny_run_writes_every_step(tmp_path):
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "experiments.bench_sparse",
            "--sizes",
            "200",
            "--out",
            str(tmp_path),
            "--blas-threads",
            "1",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    rows = json.loads((tmp_path / "bench_sparse.json").read_text())["rows"]
    r = rows[0]
    assert set(r["seconds"]) == {
        "simulate",
        "save",
        "load_validate",
        "validate",
        "check_anchoring",
        "build_range_data",
        "mds_map",
        "crlb",
    }
    assert r["n_nodes"] == 204 and r["n_anchors"] == 4 and r["anchored"] and r["peak_rss_mb"] > 0
    assert 0 < r["crlb_rmse"] < r["mds_rmse"]  # MDS is far from efficient
