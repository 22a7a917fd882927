"""Ch.5 statistical targets (thesis §5), on the seeds of the shipped configs.  Long: marked ``slow``.

    python -m pytest tests/test_exploration_slow.py -m slow -q

Selected like every slow test: the README's ``-m "not slow"`` leaves them out.
The decided targets run the shipped configs through the driver, so the test
and the experiment command check the same thing.  Thesis figures reported as
not reproduced (BFT at ratio 1.4 >= 92%, Fig. 5.8 with N = 1) are readings in
the configs' ``targets.not_reproduced``, not tests.

Every test uses fixed seeds, so it is deterministic: it fails only if the
code changes what it computes.  The false-alarm rates quoted are those of a
fresh set of worlds (another seed) drawn from the measured success rate.
"""

import pytest
import yaml

from experiments import exploration as drv
from sensorcal_jax.exploration import trials

pytestmark = pytest.mark.slow


SPEC = {"bft": {"name": "bft"}, "bfet": {"name": "bfet"}, "lbe": {"name": "lbe", "p": 0.99}}
RUN = {"until": "coverage", "steps": 0, "max_steps": 200_000}


def _fraction(strategy, ratio, n_nodes=10, n=100, n_trials=100, seed=57, planar=False):
    recs = [
        trials.sweep_trial(
            {
                "key": 0,
                "seed": seed,
                "trial": t,
                "n_nodes": n_nodes,
                "edge_ratio": ratio,
                "strategy": SPEC[strategy],
                "run": RUN,
                "n": n,
                "planar": planar,
            }
        )
        for t in range(n_trials)
    ]
    return sum(r["solved"] for r in recs) / n_trials


def _run_config(path, tmp_path, values=None):
    """The shipped config (``values`` replacing its ``sweep.values``) through the driver, no figures."""
    raw = yaml.safe_load(open(path))
    if values is not None:
        raw["sweep"]["values"] = values
    raw.setdefault("output", {})["plots"] = False
    return drv.run(drv.resolve_config(raw), str(tmp_path), progress=False)


@pytest.mark.parametrize(
    "strategy, ratio, target",
    [("bft", 1.2, 0.97), ("bfet", 1.2, 0.97), ("lbe", 1.2, 0.97), ("bfet", 1.4, 0.92), ("lbe", 1.4, 0.92)],
)
def test_fig5_7_ten_nodes(strategy, ratio, target):
    """Fig. 5.7a: N = 100, until edge coverage, 100 random 10-node graphs (fig5_7.yaml's seed).  Measured
    100 / 100 / 100 / 98 / 99%; a fresh 100 worlds at a true 98% fall below 92% with probability < 0.1%."""
    assert _fraction(strategy, ratio) >= target


def test_fig5_7_bft_ratio_1_4_on_1000_worlds(tmp_path):
    """What holds of the thesis' BFT >= 92% at ratio 1.4 (fig5_7_bft_1000.yaml, seed 7): at least 84% of
    1000 worlds.  Measured 86.2%; Monte Carlo sd of a 1000-world fraction there is 1.1 points, so 84% is
    2 sd below the measurement and a fresh set of 1000 worlds falls below it about 2% of the time."""
    s = _run_config("configs/exploration/fig5_7_bft_1000.yaml", tmp_path)
    (row,) = s["results"]
    assert row["trials"] == 1000 and row["strategy"] == "BFT" and row["x"] == 1.4
    assert s["checks"]["n10_BFT_x1.4"]["pass"], row["fraction"]


def test_weighted_search_not_worse_than_dst_at_equal_memory(tmp_path):
    """Table 5.1 at ratios 1.2 and 1.4 (table5_1.yaml's seed; 1.6 is left to the config, it takes minutes):
    per trial DST first, then the weighted search with N = DST's memory on the same trace.  Weighted not worse:
    the one-sided exact McNemar test (binomial on the discordant pairs; alternative: weighted worse) does not
    reject at p = 0.05.  False-alarm rate at most 5% per ratio (exact test, conservative), at most 10% for the
    two, if the searches are equally good.  Both also solve >= 90% (measured 93-98%)."""
    s = _run_config("configs/exploration/table5_1.yaml", tmp_path, values=[1.2, 1.4])
    for r in s["results"]:
        c = s["checks"][f"weighted_not_worse_x{r['edge_ratio']}"]
        assert c["pass"] and c["value"]["p"] >= 0.05, (r["edge_ratio"], c)
        assert r["beam_solved"] >= 90 and r["dst_solved"] >= 90, r


@pytest.mark.parametrize("name", ["a", "b"])
def test_fig5_8_stand_ins_solved_with_doubling(tmp_path, name):
    """Fig. 5.8 stand-ins (fig5_8*_doubling.yaml): every one of the 20 random starts solved by doubling N,
    each with N <= 64.  20 / 20 bounds the per-start failure rate below 14% (one-sided 95%, 1 - 0.05^(1/20))."""
    s = _run_config(f"configs/exploration/fig5_8{name}_doubling.yaml", tmp_path)
    assert s["checks"]["solved_fraction"]["pass"] and s["aggregate"]["solved"] == 20
    assert max(t["n_used"] for t in s["per_trial"]) <= 64


@pytest.mark.parametrize("strategy, ratio", [("bft", 1.4), ("bfet", 2.0), ("lbe", 2.0)])
def test_fig5_7_with_planar_hypotheses(strategy, ratio):
    """Extension: keeping only planar hypotheses lifts BFT to the thesis' 92% at ratio 1.4, and BFET and LBE
    to >= 97% even at ratio 2.0 (same worlds and walks as fig5_7.yaml; measured 100 / 100 / 100%)."""
    target = 0.92 if strategy == "bft" else 0.97
    assert _fraction(strategy, ratio, planar=True) >= target


def test_fig5_10_example_fifty_nodes():
    """The example of docs/fig5_10.png (fig5_10.yaml, trial 3): 50 nodes, ratio 1.2, LBE, N = 1000 -- solved,
    the true map ranked first from before coverage onwards, in well under the thesis' hour."""
    p = {
        "seed": 510,
        "trial": 3,
        "world_file": None,
        "n_nodes": 50,
        "edge_ratio": 1.2,
        "strategy": {"name": "lbe", "p": 0.99},
        "run": RUN,
        "search": {
            "method": "beam",
            "n": 1000,
            "planar": False,
            "gamma": 1.05,
            "c": 2.0,
            "max_models": None,
            "n_start": 1,
            "n_max": 10_000,
            "stop_at": 1000,
        },
        "keep": False,
    }
    s, _ = trials.single_trial(p)
    assert s["solved"] and s["true_rank"] == 1
    assert s["true_model_rank_one_from"] is not None and s["true_model_rank_one_from"] <= s["coverage_step"]
    assert s["runtime_s"] < 3600
