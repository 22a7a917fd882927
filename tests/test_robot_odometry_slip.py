"""Slip-aware odometry (models.odometry_slip): the JAX mixture against the NumPy reference, its normalisation by
quadrature, its limits, the noise model's checks, and the Laplace evidence's ranking against importance sampling."""

import math
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sensorcal_jax.localization.robot.compare import noise_evidence_grid
from sensorcal_jax.localization.robot.laplace import importance_log_evidence, laplace_log_evidence
from sensorcal_jax.localization.robot.optimize import map_estimate
from sensorcal_jax.localization.robot.sampler import model_of
from sensorcal_jax.models import odometry_slip as osl
from sensorcal_jax.models import robot as rm
from sensorcal_jax.models import robot_reference as ref
from sensorcal_jax.sim.robot import simulate_robot

# compiled whole, once per shape (op by op, each of the mixture's ops compiles on its own for every shape)
_odometry_logdensity = jax.jit(rm.odometry_logdensity)


def _model64(u, noise):
    """A model of odometry u (one dummy sighting: only the odometry term is evaluated), float64."""
    return rm.prepare(
        u, np.zeros(1, int), np.zeros(1, int), np.array([[1.0, 0.0]]), "range_bearing", 1, noise, dtype=jnp.float64
    )


@pytest.mark.parametrize("d,T,p,k", [(2, 7, 0.05, 5.0), (3, 5, 0.3, 2.0), (3, 40, 0.01, 20.0), (2, 1, 0.5, 1.0)])
def test_odometry_logdensity_matches_reference(d, T, p, k):
    rng = np.random.default_rng(T + d)
    u = np.column_stack([rng.normal(0, 0.5, T), rng.uniform(0.1, 2.0, T)] + ([rng.normal(0, 0.3, T)] if d == 3 else []))
    noise = rm.NoiseModel(odo_slip_p=p, odo_slip_k=k)
    sd = noise.odometry_sd(u)
    # 3 chains; residuals from nominal to several slip sds, one past the rotation's wrap
    inc = u[..., None] + sd[..., None] * rng.normal(0, 1.0, (T, d, 3)) * rng.choice([1.0, k, 3 * k], (T, d, 3))
    inc[0, 0, 1] += 2 * np.pi
    with jax.enable_x64(True):
        got = np.asarray(_odometry_logdensity(jnp.asarray(inc), _model64(u, noise)))
    want = ref.odometry_logdensity(inc, u, noise)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("p,k", [(0.05, 5.0), (0.2, 10.0), (0.5, 1.5)])
def test_density_integrates_to_one_per_component(p, k):
    """One step of (rotation, translation, rotation2): each component's density, the others held at their
    measured values (their known factor divided out), integrates to one over the component (trapezoid rule)."""
    u = np.array([[0.1, 0.8, -0.05]])
    noise = rm.NoiseModel(odo_slip_p=p, odo_slip_k=k)
    sd = noise.odometry_sd(u)[0]
    at_zero = math.log((1 - p) + p / k) - 0.5 * math.log(2 * math.pi)  # a component's log density at r = 0, x sd
    with jax.enable_x64(True):
        model = _model64(u, noise)
        for j in range(3):
            x = np.linspace(-14 * k * sd[j], 14 * k * sd[j], 40001)
            inc = np.repeat(u[..., None], x.size, axis=2)
            inc[0, j] += x
            logf = np.asarray(_odometry_logdensity(jnp.asarray(inc), model))
            others = sum(at_zero - math.log(sd[i]) for i in range(3) if i != j)
            assert np.trapezoid(np.exp(logf - others), x) == pytest.approx(1.0, abs=1e-8), j


def test_off_is_the_white_model_and_k_one_is_white_too():
    log = simulate_robot(n_sensors=3, n_steps=6, noise="moderate", kind="range_bearing", seed=2)
    assert log.noise.white and not log.noise.slip
    rng = np.random.default_rng(0)
    inc = jnp.asarray(log.odometry[..., None] + 0.05 * rng.normal(size=log.odometry.shape + (4,)))
    with jax.enable_x64(True):
        white_model = _model64(log.odometry, log.noise)
        assert white_model.odo_slip is None
        white = np.asarray(_odometry_logdensity(inc, white_model))
        one = np.asarray(
            _odometry_logdensity(inc, _model64(log.odometry, replace(log.noise, odo_slip_p=0.3, odo_slip_k=1.0)))
        )
        slip = np.asarray(_odometry_logdensity(inc, _model64(log.odometry, replace(log.noise, odo_slip_p=0.3))))
    np.testing.assert_allclose(one, white, rtol=1e-12)
    assert np.all(slip != white)


def test_responsibility_is_the_slip_components_posterior():
    c = osl.slip_constants(0.05, 5.0)
    r = jnp.asarray(np.array([0.0, 2.0, 4.0, 8.0])[:, None])
    got = np.asarray(osl.slip_responsibility(r, jnp.asarray(c)))[:, 0]
    phi = lambda x, s: np.exp(-0.5 * (x / s) ** 2) / s
    x = np.array([0.0, 2.0, 4.0, 8.0])
    want = 0.05 * phi(x, 5.0) / (0.95 * phi(x, 1.0) + 0.05 * phi(x, 5.0))
    np.testing.assert_allclose(got, want, rtol=1e-5)
    assert got[0] < 0.02 and got[-1] > 0.999 and np.all(np.diff(got) > 0)


@pytest.mark.parametrize(
    "kw,field",
    [
        ({"odo_slip_p": -0.1}, "odo_slip_p"),
        ({"odo_slip_p": 1.0}, "odo_slip_p"),
        ({"odo_slip_k": 0.5}, "odo_slip_k"),
        ({"odo_slip_k": float("inf")}, "odo_slip_k"),
        ({"odo_slip_p": True}, "odo_slip_p"),
        ({"odo_slip_p": 0.1, "odo_bias_sd": 1.0}, "odo_bias_sd and odo_slip_p"),
    ],
)
def test_noise_model_validation(kw, field):
    with pytest.raises(ValueError, match=field):
        rm.NoiseModel(**kw)


def _slipped_log():
    """A small simulated range-bearing log (4 sensors, 16 steps) with two slip events put into its odometry: the
    translation of step 5 read 8 sds long, the rotation of step 11 8 sds short."""
    log = simulate_robot(n_sensors=4, n_steps=16, noise="moderate", kind="range_bearing", seed=3)
    u = log.odometry.copy()
    sd = log.noise.odometry_sd(u)
    u[5, 1] += 8 * sd[5, 1]
    u[11, 0] -= 8 * sd[11, 0]
    return replace(log, odometry=u)


def test_laplace_evidence_ranks_the_odometry_models_as_importance_sampling_does():
    """On the slipped log the Laplace evidence of the white, the biased and two slip models (at the Rao-Blackwellized
    mode) against importance sampling of the same path density (a t proposal, 5e4 draws): the same ranking, each
    within 1 nat (the mixture's Laplace evidence is approximate; the gaps between the models are 1.5-70 nats)."""
    log = _slipped_log()
    models = {
        "white": log.noise,
        "bias": replace(log.noise, odo_bias_sd=1.0, odo_bias_corr=0.9),
        "slip": replace(log.noise, odo_slip_p=0.05, odo_slip_k=5.0),
        "slip_wide": replace(log.noise, odo_slip_p=0.2, odo_slip_k=10.0),
    }
    lap, imp = {}, {}
    for name, noise in models.items():
        model = model_of(log, noise)
        mode = map_estimate(model, "lbfgs", exact=False).increments
        lap[name] = laplace_log_evidence(model, mode)
        r = importance_log_evidence(model, mode, n=50_000, seed=1)
        assert r["ess"] > 100 and r["se"] < 0.2, (name, r)
        imp[name] = r["log_evidence"]
        assert abs(lap[name] - imp[name]) < 1.0, (name, lap[name], r)
    assert sorted(lap, key=lap.get) == sorted(imp, key=imp.get), (lap, imp)
    assert max(lap, key=lap.get).startswith("slip") and imp["slip"] - imp["white"] > 50


def test_evidence_grid_compares_white_bias_and_slip():
    log = _slipped_log()
    fit = noise_evidence_grid(log, log.noise, [1.0], [1.0], bias=[(0, 0), (1.0, 0.9)], slip=[(0.05, 5.0), (0, 3)])
    assert set(fit["log_evidence"]) == {"1,1,0,0,0,1", "1,1,1,0.9,0,1", "1,1,0,0,0.05,5"}
    assert fit["model"] == "slip" and fit["best"] == [1.0, 1.0, 0.0, 0.0, 0.05, 5.0]
    assert set(fit["by_model"]) == {"white", "bias", "slip"}
    assert fit["model_margin"] == pytest.approx(fit["by_model"]["slip"] - fit["by_model"]["bias"])
    assert fit["best_minus_given"] == pytest.approx(fit["by_model"]["slip"] - fit["by_model"]["white"])
    assert fit["model_margin"] > 10
