"""RSS localization end to end: the sampler against an exact importance-sampling reference on a tiny network,
the pipeline's summary, and the driver on a real RSS folder on disk."""

import json
import math
import os

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

from sensorcal_jax.io.rss import RSSProblem, write_rss_folder  # noqa: E402
from sensorcal_jax.localization.range.rss_localize import RSSSettings, localize_rss  # noqa: E402
from sensorcal_jax.localization.range.rss_map import build_model, fit_map, free_to_position  # noqa: E402
from sensorcal_jax.localization.range.rss_sampler import RSSSamplerSettings, run_sampler  # noqa: E402
from sensorcal_jax.mcmc import diagnostics  # noqa: E402
from sensorcal_jax.models import rss  # noqa: E402
from sensorcal_jax.sim.rss_network import simulate_rss_network  # noqa: E402

# Every run of the module samples a 7-node network (4 corner anchors) with 8 chains and chunks of 500 draws, the
# shapes of the sampler's compiled programs (the tuning windows and the burn-in are not): it is compiled once.
N_NODES = 7
SHORT = RSSSamplerSettings(
    n_chains=8, tune_windows=4, tune_window_sweeps=10, burn_in=20, chunk_draws=500, max_draws=500
)


def _tiny():
    """4 corner anchors of a 10 m square and three unknown nodes, 2 readings per directed link."""
    return simulate_rss_network(seed=3, n_nodes=N_NODES, area=(10.0, 10.0), sigma_db=4.0, rho=0.5, repeats=2)


# one compiled program for the 200,000 draws' density (run op by op it compiled every operation at that shape)
_logdensity = jax.jit(rss.logdensity, static_argnums=(2, 3))


def _is_round(model, center, cov, n_draws, rng, nu=5.0):
    """Self-normalised importance sampling from a multivariate t (nu dof) at center with scale matrix cov:
    (draws, normalised weights)."""
    k = len(center)
    L = np.linalg.cholesky(cov)
    u = rng.standard_normal((n_draws, k)) * np.sqrt(nu / rng.chisquare(nu, n_draws))[:, None]
    th = center + u @ L.T
    logq = -0.5 * (nu + k) * np.log1p(np.sum(u**2, 1) / nu)  # up to a constant (the map to theta is linear)
    pos = free_to_position(model, jnp.asarray(th.T, jnp.float32))
    logp = np.asarray(_logdensity(pos, model.data, model.layout, model.prior), float)
    lw = np.where(np.isfinite(logp), logp - logq, -np.inf)
    w = np.exp(lw - lw.max())
    return th, w / w.sum()


def _importance_reference(model, mode, n_draws=200_000, seed=0):
    """E[theta], sd and the effective sample size under the posterior by two rounds of importance sampling: a
    pilot around the mode with twice the Laplace covariance, then a proposal with the pilot's weighted moments
    (x1.5).  The density is models.rss.logdensity, itself checked against scipy's multivariate normal on the raw
    readings in test_models_rss.py."""
    rng = np.random.default_rng(seed)
    th, w = _is_round(model, mode.theta, 2.0 * mode.cov, n_draws, rng)
    m = w @ th
    C = (th - m).T @ ((th - m) * w[:, None])
    th, w = _is_round(model, m, 1.5 * C, n_draws, rng)
    mean = w @ th
    sd = np.sqrt(w @ (th - mean) ** 2)
    return mean, sd, 1.0 / np.sum(w**2)


def test_sampler_matches_importance_sampling_on_a_tiny_network():
    p = _tiny()
    model = build_model(p, rss.RSSVariant(shared=True))
    mode = fit_map(model, p.truth, {"p0": -37.0, "n": 2.4, "sigma": 4.0, "rho": 0.5})
    ref_mean, ref_sd, ess = _importance_reference(model, mode)
    assert ess > 2_000  # the proposal covers the posterior: the reference's own error is small (in tol below)
    s = RSSSamplerSettings(n_chains=8, chunk_draws=500, max_draws=1000, rhat_target=1.02)
    run = run_sampler(model, mode.theta, mode.cov, s, seed=1)
    U = len(model.unknown)
    draws = np.concatenate(
        [run.positions[:, :, model.unknown].reshape(run.positions.shape[:2] + (2 * U,)), run.channel_z], axis=-1
    )
    got = draws.reshape(-1, draws.shape[-1]).mean(0)
    mcse = diagnostics.mcse_mean(draws)
    # importance-sampling error of a mean ~ sd / sqrt(ess); both errors together, 4.5 of their sd (every
    # coordinate: 10 of them, so a false alarm is ~7e-5)
    tol = 4.5 * np.sqrt(mcse**2 + ref_sd**2 / ess)
    assert np.all(np.abs(got - ref_mean) < tol), (got, ref_mean, tol)
    assert run.converged and max(run.rhat_trace) < 1.2


def test_localize_rss_summary_keys_and_names():
    p = simulate_rss_network(seed=0, n_nodes=N_NODES, area=(10.0, 10.0))
    post = localize_rss(
        p, RSSSettings(candidates=("shared+gaussian", "directed+gaussian"), map_jitter=1, sampler=SHORT)
    )
    s = post.summary()
    assert s["variant"] in ("shared+gaussian", "directed+gaussian")
    assert [r["variant"] for r in s["evidence"]][0] == s["variant"]  # largest evidence first, and chosen
    assert set(s["sensor_mean"]) == set(p.names) and np.shape(s["sensor_cov"][p.names[5]]) == (2, 2)
    assert s["sensor_mean"][p.names[0]] == pytest.approx(list(p.anchor_positions[0]))  # an anchor stays put
    for k in ("rmse", "coverage_90", "crlb_rmse", "peers", "oracle_channel", "channel"):
        assert k in s
    assert {"p0", "n", "sigma"} <= set(s["channel"])
    assert s["peers"]["ml"]["rmse"] > 0 and math.isfinite(s["crlb_rmse"])


def test_localize_rss_without_truth_scores_nothing():
    p = simulate_rss_network(seed=1, n_nodes=N_NODES, area=(10.0, 10.0))
    q = RSSProblem.from_arrays(p.names, p.tx, p.rx, p.rss_db, p.anchors, p.anchor_positions, area=p.area)
    s = localize_rss(q, RSSSettings(variant="shared+gaussian", map_jitter=0, sampler=SHORT)).summary()
    assert "rmse" not in s and "coverage_90" not in s and s["oracle_channel"] if "oracle_channel" in s else True
    assert len(s["sensor_mean"]) == N_NODES


def test_settings_refuse_bad_values():
    with pytest.raises(ValueError, match="variant"):
        RSSSettings(variant="shared")
    with pytest.raises(ValueError, match="candidates"):
        RSSSettings(candidates=("nope",))
    with pytest.raises(ValueError, match="n_chains"):
        RSSSamplerSettings(n_chains=1)
    with pytest.raises(ValueError, match="rhat_target"):
        RSSSamplerSettings(rhat_target=1.0)


def test_driver_on_an_rss_folder(tmp_path):
    from experiments.pslp import DRIVER
    from sensorcal_jax.runs.config import ConfigError

    p = simulate_rss_network(seed=2, n_nodes=N_NODES, area=(10.0, 10.0))
    folder = tmp_path / "net"
    write_rss_folder(p, str(folder))
    cfg = {
        "name": "t",
        "data": {"rss": {"folder": str(folder)}},
        "output": {"plots": False},
        "rss": {
            "candidates": ["shared+gaussian"],
            "map_jitter": 0,
            "n_chains": SHORT.n_chains,
            "tune_windows": 3,
            "tune_window_sweeps": 10,
            "burn_in": 10,
            "chunk_draws": SHORT.chunk_draws,
            "max_draws": SHORT.max_draws,
        },
    }
    out = tmp_path / "run"
    s = DRIVER(cfg, out=str(out))
    assert s["kind"] == "rss" and s["variant"] == "shared+gaussian"
    on_disk = json.loads((out / "summary.json").read_text())
    assert set(on_disk["sensor_mean"]) == set(p.names)
    assert os.path.getsize(out / "posterior.nc") > 0
    import arviz as az

    idata = az.from_netcdf(str(out / "posterior.nc"))
    assert idata.posterior["position"].shape[-2:] == (N_NODES, 2) and "n" in idata.posterior
    with pytest.raises(ConfigError, match="several RSS sources"):
        DRIVER({"data": {"rss": {"folder": str(folder)}, "utah44": {"path": "x"}}}, out=str(tmp_path / "o"))
    with pytest.raises(ConfigError, match="trials must be 1"):
        DRIVER({"trials": 2, "data": {"rss": {"folder": str(folder)}}}, out=str(tmp_path / "o"))
    with pytest.raises(ConfigError, match="data.rss"):
        DRIVER({"data": {"rss": {"folder": str(tmp_path / "missing")}}}, out=str(tmp_path / "o"))


def test_prior_box_is_the_problems_and_names_nodes_the_start_puts_far_outside():
    from sensorcal_jax.localization.range.rss_localize import prior_box, start_point

    p = simulate_rss_network(seed=4, n_nodes=20, area=(20.0, 20.0), anchors=3)
    st = start_point(p)
    box, outside = prior_box(p, st["positions"])
    assert np.allclose(box, p.area) and outside == []
    far = np.asarray(st["positions"], float).copy()
    k = int(p.unknown[0])
    far[k] = p.area[1] + 20.0
    assert prior_box(p, far)[1] == [p.names[k]]


def test_range_runs_refuse_the_rss_kind():
    from experiments import pslp
    from sensorcal_jax.runs.config import ConfigError

    with pytest.raises(ConfigError, match="reads dB"):
        pslp._model(pslp.resolve_config({"measurement": {"kind": "rss"}}))


def test_range_localize_refuses_the_rss_kind():
    from sensorcal_jax.localization import localize
    from sensorcal_jax.models.measurement import MeasurementModel
    from sensorcal_jax.sim import simulate_range_network

    with pytest.raises(ValueError, match="reads dB"):
        localize(simulate_range_network(seed=0, n_sensors=8), MeasurementModel("rss"), progress=False)
