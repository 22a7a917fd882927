"""The Level-One API: ``MCEMSettings`` (validation, keyword overrides), the edge R-hat across chains,
``TopologyResult.save`` / ``load``, and the driver's settings from a config's ``inference`` section."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, fields

import numpy as np
import pytest

from sensorcal_jax.mcmc.diagnostics import psrf
from sensorcal_jax.topology import THRESHOLD, MCEMSettings, TopologyResult, edge_rhat, infer_topology
from sensorcal_jax.topology.metrics import max_edge_rhat

# the tiny problem: 5-node planar graph, 2 agents, 600 observations; K = 6, 4 EM iterations
SMALL = MCEMSettings(K=6, max_iter=4)


@pytest.fixture(scope="module")
def small():
    """(true graph, events, positions, result) of the tiny problem, simulated by the driver."""
    from experiments import topology as T

    cfg = T.resolve_config({"seed": 3, "data": {"n_nodes": 5, "edge_ratio": 1.5, "n_agents": 2, "n_observations": 600}})
    ev, g, pos = T._world(cfg, 0)
    return g, ev, pos, infer_topology(ev, 2, -10.0, SMALL, seed=4, positions=pos)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"K": 0}, "K must be an integer >= 1"),
        ({"K": 2.0}, "K must be an integer"),
        ({"K": True}, "K must be"),
        ({"n_chains": 0}, "n_chains must be an integer >= 1"),
        ({"n_chains": False}, "n_chains must be"),
        ({"max_iter": 0}, "max_iter must be"),
        ({"patience": 0}, "patience must be"),
        ({"n_single": -1}, "n_single must be an integer >= 0"),
        ({"n_swap": 1.5}, "n_swap must be"),
        ({"min_burnin": -1}, "min_burnin must be"),
        ({"max_burnin": 0}, "max_burnin must be an integer >= 1"),
        ({"family": "weibull"}, "family must be one of"),
        ({"stride": 1}, "stride must be an integer >= 2"),
        ({"stride": True}, "stride must be"),
        ({"tol": -0.1}, "tol must be a finite number >= 0"),
        ({"tol": math.nan}, "tol must be"),
        ({"tol": True}, "tol must be"),
        ({"tol": "0.1"}, "tol must be"),
        ({"ss_pseudocount": math.inf}, "ss_pseudocount must be"),
        ({"a_pseudocount": -1.0}, "a_pseudocount must be"),
        ({"mu0": 0.0}, "mu0 must be a finite number > 0"),
        ({"sd0": -1.0}, "sd0 must be"),
        ({"min_sd": math.inf}, "min_sd must be"),
        ({"mu0": False}, "mu0 must be"),
    ],
)
def test_settings_reject_bad_values_naming_the_field(kw, match):
    with pytest.raises(ValueError, match=match):
        MCEMSettings(**kw)


def test_settings_defaults_normalisation_and_overrides():
    s = MCEMSettings()
    assert (s.K, s.n_chains, s.max_iter, s.tol, s.family) == (20, 2, 50, 0.01, "truncnorm")
    t = MCEMSettings(K=np.int64(5), tol=1, mu0=np.float32(2.0))
    assert type(t.K) is int and type(t.tol) is float and type(t.mu0) is float and t.tol == 1.0
    assert MCEMSettings.resolve() == s
    assert MCEMSettings.resolve(t) is t
    assert MCEMSettings.resolve(t, K=7) == MCEMSettings(K=7, tol=1.0, mu0=2.0)
    with pytest.raises(ValueError, match="K must be"):
        MCEMSettings.resolve(t, K=0)
    with pytest.raises(TypeError, match=r"unknown MCEMSettings field\(s\) \['k'\]"):
        MCEMSettings.resolve(k=5)
    with pytest.raises(ValueError, match="settings must be an MCEMSettings, got int"):
        MCEMSettings.resolve(20)
    with pytest.raises(ValueError, match="settings must be an MCEMSettings"):
        infer_topology(([0.0, 1.0, 2.0], [0, 1, 0]), 1, -5.0, {"K": 5})
    with pytest.raises(ValueError, match="seed must be an integer"):
        infer_topology(([0.0, 1.0, 2.0], [0, 1, 0]), 1, -5.0, seed=1.5)


def test_keyword_overrides_equal_the_settings_object(small):
    """``infer_topology(ev, N, l, K=6, max_iter=4)`` builds the same MCEMSettings as ``SMALL``: same run."""
    _, tr, pos, res = small
    again = infer_topology(tr, 2, -10.0, seed=4, positions=pos, K=6, max_iter=4)
    np.testing.assert_array_equal(again.theta.A, res.theta.A)
    np.testing.assert_array_equal(again.samples, res.samples)
    assert again.n_iterations == res.n_iterations and again.settings == res.settings


def test_two_chains_by_default_and_the_edge_rhat(small):
    """The default run has 2 chains in the samples' trailing axis; its edge R-hat is psrf, across the chains,
    of the per-sample transition matrices (recomputed here from the result's own samples would need the
    E-step's theta, so it is checked by its shape, its summary and its history instead)."""
    _, tr, _, res = small
    K, n = SMALL.K, len(tr.times)
    assert res.n_chains == 2 and res.samples.shape == (K, n, 2)
    m = res.n_sensors
    assert res.edge_rhat.shape == (m + 1, m + 1)
    finite = res.edge_rhat[np.isfinite(res.edge_rhat)]
    assert finite.size > 0 and np.all(finite > 0)
    adj = res.adjacency()
    assert adj.any()
    assert res.summary()["max_edge_rhat"] == np.max(res.edge_rhat[:m, :m][adj]) == res.history[-1]["max_edge_rhat"]
    assert all("max_edge_rhat" in h for h in res.history)
    one = infer_topology(tr, 2, -10.0, SMALL, seed=4, n_chains=1)
    assert one.edge_rhat is None and math.isnan(one.summary()["max_edge_rhat"]) and one.samples.shape == (K, n, 1)


def test_edge_rhat_is_psrf_across_chains():
    rng = np.random.default_rng(0)
    p = rng.dirichlet(np.ones(4), size=(3, 20, 4))  # (C, K, M+1, M+1)
    np.testing.assert_allclose(edge_rhat(p), psrf(p))
    # identical chains give R-hat <= 1 (no between-chain spread); shifted chains give R-hat >> 1
    same = np.repeat(p[:1], 2, axis=0)
    assert np.all(edge_rhat(same) <= 1.0)
    apart = np.stack([p[0], p[0] + 1.0])
    assert np.all(edge_rhat(apart) > 3.0)
    # constant entries: nan everywhere constant, inf when constant within chains but not across them
    q = p[:2].copy()
    q[:, :, 0, 0] = 0.5
    q[0, :, 1, 1], q[1, :, 1, 1] = 0.25, 0.5  # exact in binary: zero within-chain variance
    r = edge_rhat(q)
    assert math.isnan(r[0, 0]) and r[1, 1] == math.inf
    # the largest over the inferred edges (sensor block, a > THRESHOLD): the inf entry only when it is one
    A = np.full((4, 4), 0.05)
    A[0, 1] = A[2, 0] = 0.5
    assert max_edge_rhat(r, A) == max(r[0, 1], r[2, 0]) < math.inf
    A[1, 1] = 0.3
    assert max_edge_rhat(r, A) == math.inf
    A[0, 0], A[1, 1] = 0.3, 0.0  # a nan entry is skipped
    assert max_edge_rhat(r, A) == max(r[0, 1], r[2, 0])
    assert math.isnan(max_edge_rhat(r, np.zeros((4, 4)))) and math.isnan(max_edge_rhat(None, A))
    assert edge_rhat(p[:1]) is None and edge_rhat(p[:, :3]) is None  # one chain; fewer than 4 draws
    with pytest.raises(ValueError, match="edge_probs must have shape"):
        edge_rhat(p[0])


def _assert_summary_equal(a: dict, b: dict):
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], float) and math.isnan(a[k]):
            assert isinstance(b[k], float) and math.isnan(b[k]), k
        else:
            assert a[k] == b[k], k


def test_save_load_round_trip(small, tmp_path):
    g, _, _, res = small
    assert res.save(tmp_path / "r") == tmp_path / "r"
    back = TopologyResult.load(tmp_path / "r")
    _assert_summary_equal(back.summary(), res.summary())
    for name in ("samples", "times", "sensor", "positions", "edge_rhat"):
        a, b = getattr(res, name), getattr(back, name)
        assert a.dtype == b.dtype, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    for x, y in zip(res.theta, back.theta):
        np.testing.assert_array_equal(x, y)
    assert (back.labels, back.n_agents, back.family, back.K, back.n_chains, back.converged, back.wall_time_s) == (
        res.labels,
        res.n_agents,
        res.family,
        res.K,
        res.n_chains,
        res.converged,
        res.wall_time_s,
    )
    assert back.settings == res.settings
    assert len(back.history) == len(res.history)
    for h, k in zip(back.history, res.history):
        np.testing.assert_array_equal(h.pop("A"), k["A"])
        _assert_summary_equal(h, {key: v for key, v in k.items() if key != "A"})
    assert back.metrics(g) == res.metrics(g)
    # topology.json is the record: the graph thresholded at THRESHOLD
    t = json.loads((tmp_path / "r" / "topology.json").read_text())
    assert t == json.loads(json.dumps(res.record()))
    assert t["threshold"] == THRESHOLD
    assert t["edges"] == [list(e) for e in res.summary()["edges"]]
    # a given record replaces the default one; a one-chain result (no R-hat, no positions) round-trips too
    one = TopologyResult(
        **{**res.__dict__, "edge_rhat": None, "positions": None, "n_chains": 1, "samples": res.samples[:, :, :1]}
    )
    one.save(tmp_path / "one", record={"x": 1})
    assert json.loads((tmp_path / "one" / "topology.json").read_text()) == {"x": 1}
    b1 = TopologyResult.load(tmp_path / "one")
    assert b1.edge_rhat is None and b1.positions is None and b1.samples.shape[2] == 1
    with pytest.raises(ValueError, match="does not exist"):
        TopologyResult.load(tmp_path / "nowhere")


def test_driver_builds_the_settings_from_the_inference_section():
    from experiments import topology as T

    cfg = T.resolve_config({"inference": {"K": 7, "n_swap": 4, "mu0": None, "max_iter": None}})
    s = T.mcem_settings(cfg["inference"])
    assert s == MCEMSettings(K=7, n_swap=4)  # null: the library default
    # the config's Level-One defaults are the library's
    inf0 = T.resolve_config({})["inference"]
    assert {f.name: inf0[f.name] for f in fields(MCEMSettings)} == asdict(MCEMSettings())
    for bad, msg in (
        ({"n_chains": 0}, "n_chains must be an integer >= 1"),
        ({"tol": "x"}, "tol must be"),
        ({"family": "x"}, "family must be one of"),
    ):
        with pytest.raises(ValueError, match=msg):
            T.resolve_config({"inference": bad})
