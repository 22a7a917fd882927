"""The Ch.6 benchmark's plumbing: interleaved timing phases, ratios, targets and the table (no sampling)."""

from __future__ import annotations

import numpy as np
import pytest

from experiments import bench_pslp
from experiments._bench_pslp_report import table
from experiments._bench_pslp_samplers import _phase, _segments


def test_phase_runs_each_segment_per_step_and_records_every_chunk():
    calls = []

    def chunk(w, state):
        calls.append(w)
        return state + 1, 10 * w

    rec = {}
    g = _phase(7, 3, 0, chunk, rec)
    assert [len(s) for s in _segments(7, 3)] == [3, 2, 2]
    next(g)
    assert calls == [0, 1, 2] and rec == {}  # one segment per step, nothing recorded yet
    next(g)
    next(g)
    assert calls == list(range(7))
    assert next(g, "done") == "done"  # the K+1-th step records and ends
    assert rec["outs"] == [10 * w for w in range(7)] and rec["final"] == 7
    assert len(rec["chunk_times"]) == 7 and all(t >= 0 for t in rec["chunk_times"])


def _results(ring_ess_s):
    """A hand-made results dict (two of ours, two NumPy, RMH, NUTS) with known ratios."""

    def sampled(ess, seconds, **kw):
        return {"min_ess": ess, "min_ess_per_s": ess / seconds, "sample_s": seconds, "sample_s_robust": seconds, **kw}

    return {
        "ours_rw": sampled(
            100.0,
            0.5,
            proposals_per_s=2e6,
            proposals_per_s_robust=2e6,
            sweeps=200,
            ess_per_sweep_min=0.5,
            tune_s=0.1,
            acceptance=0.4,
        ),
        "ours_ring": sampled(
            ring_ess_s,
            1.0,
            proposals_per_s=1e6,
            proposals_per_s_robust=1e6,
            sweeps=200,
            ess_per_sweep_min=ring_ess_s / 200,
            tune_s=0.1,
            acceptance=0.3,
        ),
        "numpy_rw": {
            "sample_s": 2.0,
            "sample_s_robust": 2.0,
            "sweeps_per_chain": 4,
            "proposals_per_s": 1e4,
            "proposals_per_s_robust": 1e4,
            "acceptance": 0.4,
        },
        "numpy_ring": {
            "sample_s": 2.0,
            "sample_s_robust": 2.0,
            "sweeps_per_chain": 2,
            "proposals_per_s": 5e3,
            "proposals_per_s_robust": 5e3,
            "acceptance": 0.3,
        },
        "blackjax_rmh": sampled(80.0, 2.0, proposals_per_s=4e4, proposals_per_s_robust=4e4, acceptance=0.24),
        "blackjax_nuts": sampled(200.0, 4.0, acceptance=0.8),
    }


@pytest.mark.parametrize("ring_ess_s", [150.0, 300.0])
def test_ratios_targets_and_table(ring_ess_s):
    R = _results(ring_ess_s)
    robust = bench_pslp._ratios(R)
    # NumPy's ESS/s is implied: the JAX run's ESS per sweep x NumPy's sweeps per chain / its time
    assert R["numpy_rw"]["implied_min_ess_per_s"] == pytest.approx(0.5 * 4 / 2.0)
    assert R["ours_rw"]["proposals_per_s_vs_numpy"] == pytest.approx(200.0)
    assert R["ours_ring"]["proposals_per_s_vs_numpy"] == pytest.approx(200.0)  # vs numpy_ring
    assert R["ours_rw"]["min_ess_per_s_vs_rmh"] == pytest.approx(200.0 / 40.0)
    assert R["ours_rw"]["min_ess_per_s_vs_nuts"] == pytest.approx(200.0 / 50.0)
    assert R["ours_rw"]["min_ess_per_s_vs_nuts_seq"] is None  # no chain-by-chain NUTS in this run
    assert set(robust) == {"ours_rw", "ours_ring"}
    assert robust["ours_ring"]["min_ess_per_s_vs_rmh"] == pytest.approx(ring_ess_s / 40.0)
    targets = bench_pslp._targets(R)
    assert targets["ours_rw"]["min_ess_per_s_vs_rmh_ge_5"]["met"]  # exactly 5.0
    assert targets["ours_ring"]["min_ess_per_s_vs_rmh_ge_5"]["met"] == (ring_ess_s / 40.0 >= 5)
    R.update(
        least_squares={
            "rmse_per_start": [3.0, 2.0],
            "rmse": 2.0,
            "runtime_s": 1.0,
            "n_starts_reaching_best": 1,
            "rmse_started_at_truth": 1.9,
            "beacon_trilateration_init": {"rmse": 1.9, "runtime_s": 0.5},
        },
        crlb={"rmse": 1.7},
        posterior_mean_rmse={"ours_rw": 1.8},
    )
    text = table(
        {"results": R, "targets": targets, "ratios_load_robust": robust, "findings": ["a finding"]}, bench_pslp.METHODS
    )
    rows = [line.split()[0] for line in text.splitlines()[2:8]]
    assert rows == ["ours_rw", "ours_ring", "numpy_rw", "numpy_ring", "blackjax_rmh", "blackjax_nuts"]
    assert ("rmh_ge_5 3.75 NOT met" in text) == (ring_ess_s == 150.0)
    assert " - a finding" in text and np.isfinite(R["ours_ring"]["min_ess_per_s_vs_numpy_implied"])
