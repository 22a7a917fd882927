"""The Ch.7 sampler benchmark (experiments.bench_robot): its statistics, ratios, targets and table from hand-made
results (default run), and the --quick bench end to end (slow: compiling the sampler, NUTS and the fresh-process
localize_robot calls takes minutes on 2 cores)."""

from __future__ import annotations

import json
import os
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import bench_robot
from experiments._bench_robot_samplers import CompileMeter, _rb_draws, sensor_stats
from sensorcal_jax.runs.config import json_default


def _ar1(rng, rho, shape):
    """AR(1) chains along axis 1 with unit stationary variance."""
    x = np.empty(shape)
    x[:, 0] = rng.standard_normal((shape[0],) + shape[2:])
    for t in range(1, shape[1]):
        x[:, t] = rho * x[:, t - 1] + np.sqrt(1 - rho * rho) * rng.standard_normal((shape[0],) + shape[2:])
    return x


def test_sensor_stats_ess_of_known_chains():
    """Bulk ESS of iid draws is about the number of draws; of AR(1) chains about N (1 - rho) / (1 + rho)."""
    rng = np.random.default_rng(0)
    N = 4 * 1000
    iid = sensor_stats(rng.standard_normal((4, 1000, 3, 2)), 2.0)
    assert 0.8 * N < iid["min_ess"] <= iid["median_ess"] < 1.2 * N
    assert iid["min_ess_per_s"] == pytest.approx(iid["min_ess"] / 2.0)
    assert iid["max_split_rhat"] < 1.01 and iid["mean"].shape == (6,) and np.all(np.abs(iid["mean"]) < 0.1)
    x = _ar1(rng, 0.8, (4, 4000, 2, 2))
    ar = sensor_stats(x, 1.0, means=0.5 * x)
    expect = 4 * 4000 * 0.2 / 1.8
    assert 0.7 * expect < ar["min_ess"] <= ar["median_ess"] < 1.3 * expect
    assert ar["min_ess_conditional_means"] == pytest.approx(ar["min_ess"], rel=1e-6)  # ranks: scale-free
    assert np.all(ar["mcse"] > ar["sd"] / np.sqrt(N * 4))  # correlated draws: above the iid standard error


def test_rb_draws_have_the_conditional_moments():
    """One draw of N(mean, cov) per (chain, draw, sensor): 4 x 5000 draws of a fixed Gaussian, moments within
    5 standard errors (se of a variance ~ sqrt(2 / n) var)."""
    cov = np.array([[0.04, 0.01], [0.01, 0.02]])
    mean = np.broadcast_to(np.array([1.0, -2.0]), (4, 5000, 1, 2))
    x = _rb_draws(mean, np.broadcast_to(cov, (4, 5000, 1, 2, 2)), seed=3).reshape(-1, 2)
    n = x.shape[0]
    assert np.all(np.abs(x.mean(0) - [1.0, -2.0]) < 5 * np.sqrt(np.diag(cov) / n))
    assert np.all(np.abs(np.cov(x.T) - cov) < 5 * np.sqrt(2.0 / n) * np.sqrt(np.outer(np.diag(cov), np.diag(cov))))


def test_compile_meter_sees_a_compile():
    meter = CompileMeter()
    snap = meter.snapshot()
    c = float(np.random.default_rng().uniform())  # a new constant: a program no cache has seen
    jax.block_until_ready(jax.jit(lambda x: jnp.sin(x) * c + x @ x.T)(jnp.ones((3, 3))))
    got = meter.since(snap)
    assert got["backend_compile_s"] > 0 and got["trace_s"] > 0
    assert CompileMeter().since(meter.snapshot())["backend_compile_s"] == 0.0  # one set of listeners


def _hand_made():
    """Results with known ratios: JAX 25x the NumPy proposals/s; ours 2x nuts_joint's ESS/s, 4x nuts_rb's."""

    def sampler(min_ess, sample_s, total_s, mean):
        return {
            "min_ess": min_ess,
            "min_ess_per_s": min_ess / sample_s,
            "sample_s": sample_s,
            "sample_s_robust": sample_s,
            "min_ess_per_total_s": min_ess / total_s,
            "tune_s": 1.0,
            "compile_s": 2.0,
            "draws_per_chain": 100,
            "max_split_rhat": 1.01,
            "mean": np.asarray(mean),
            "sd": np.array([1.0, 2.0]),
            "mcse": np.array([0.1, 0.1]),
        }

    R = {
        "jax_kernel": {
            "proposals_per_s": 2.5e5,
            "proposals_per_s_robust": 2.5e5,
            "compile_s": 3.0,
            "sample_s": 1.0,
            "sweeps_per_chain": 400,
            "seconds_per_sweep": 0.0025,
        },
        "numpy_kernel": {
            "proposals_per_s": 1e4,
            "proposals_per_s_robust": 1.25e4,
            "sample_s": 4.0,
            "sweeps_per_chain": 10,
            "seconds_per_sweep": 0.4,
            "logdensity_s_one_chain": 0.01,
        },
        "ours": sampler(200.0, 1.0, 10.0, [0.0, 0.0])
        | {"psrf_first_chunk": 1.03, "density_evals": 1e4, "min_ess_per_1000_evals": 20.0},
        "nuts_joint": sampler(200.0, 2.0, 5.0, [0.3, 0.0]),
        "nuts_rb": sampler(100.0, 2.0, 10.0, [0.3, 0.2]),
    }
    for nm in ("nuts_joint", "nuts_rb"):
        R[nm].update(gradient_evals=4e4, mean_leapfrog_per_step=100.0, min_ess_per_1000_evals=R[nm]["min_ess"] / 40)
    call = lambda i, wall, comp: {
        "call": i,
        "wall_s": wall,
        "cpu_s": wall,
        "converged": True,
        "draws_per_restart": 250,
        "psrf_trace": [1.03],
        "compile": {"backend_compile_s": comp, "trace_s": 1.0, "lower_s": 0.5},
    }
    psrf = {
        "no_cache": {"calls": [call(1, 130.0, 100.0), call(2, 59.0, 45.0)]},
        "warm_cache": {"calls": [call(1, 12.0, 1.0)]},
    }
    P = SimpleNamespace(
        seed=0, T=50, n=6, d=2, C=4, per_sweep=60, log=SimpleNamespace(n_sightings=51, kind="relative_pose")
    )
    return P, R, psrf


def test_summary_ratios_targets_and_table():
    P, R, psrf = _hand_made()
    out = bench_robot.summarize(P, R, psrf, {"mode": "x"}, False, 0.0, (1.0, 1.0, 1.0))
    assert out["a_proposals"]["ratio"] == pytest.approx(25.0)
    assert out["a_proposals"]["ratio_robust"] == pytest.approx(20.0)
    b = out["b_min_ess_per_s"]
    assert b["nuts_joint"]["ours_over_nuts_joint"] == pytest.approx(2.0)
    assert b["nuts_rb"]["ours_over_nuts_rb"] == pytest.approx(4.0)
    assert b["nuts_joint"]["ours_over_nuts_joint_end_to_end"] == pytest.approx(0.5)
    t = out["targets"]
    assert t["a_proposals_per_s_vs_numpy_ge_20"]["met"] and not t["c_every_call_under_60_s"]["met"]
    assert t["c_every_call_under_60_s"]["value"] == 130.0
    cons = out["consistency_vs_nuts_joint"]
    assert cons["ours"]["max_mean_diff_over_combined_mcse"] == pytest.approx(0.3 / np.sqrt(0.02))
    assert cons["nuts_rb"]["max_mean_diff_over_combined_mcse"] == pytest.approx(0.2 / np.sqrt(0.02))
    assert out["ours_is_localize_robot"]["localize_robot_first_check"] == [1.03, 1.03]
    f = out["findings"]
    assert "10 ms for one chain" in f[0] and "0.0417 ms per proposal" in f[0]  # 2.5 ms / 60 proposals
    assert "20 (ours, density) vs 5 (nuts_joint" in f[1] and "100 vs 50 us" in f[1]
    assert f[-1].startswith("(c) warm_cache call 1: 12.0 s wall")
    md = bench_robot.table(out)
    assert "**25.0x**" in md and "NOT met" in md and "| no_cache | 2 | 59 |" in md
    json.dumps(out, default=json_default)  # serialisable


@pytest.mark.slow
def test_quick_bench_writes_its_outputs(tmp_path):
    out = bench_robot.main(["--quick", "--out", str(tmp_path)])
    with open(os.path.join(tmp_path, "bench_robot.json")) as f:
        doc = json.load(f)
    assert doc["mode"] == "quick" and doc["problem"]["n_steps"] == 10
    assert doc["a_proposals"]["ratio"] > 1.0  # compiled JAX beats the per-chain Python loops on any load
    assert 0 < doc["results"]["ours"]["min_ess"] and 0 < doc["results"]["nuts_joint"]["min_ess"]
    calls = doc["c_psrf_wall"]["fresh_cache"]["calls"]
    assert len(calls) == 2 and all(c["converged"] for c in calls)
    # the second call reuses the first's compiled programs (in memory, or from the persistent cache it filled)
    assert calls[1]["compile"]["backend_compile_s"] < 0.5 * calls[0]["compile"]["backend_compile_s"]
    assert open(os.path.join(tmp_path, "bench_robot.md")).read().startswith("# bench_robot (quick)")
    assert out["targets"].keys() == doc["targets"].keys()
