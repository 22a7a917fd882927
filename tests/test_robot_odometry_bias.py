"""The correlated odometry noise (models.odometry_bias): JAX filter vs the dense-covariance NumPy reference."""

from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sensorcal_jax.models import odometry_bias as ob
from sensorcal_jax.models import robot as rm
from sensorcal_jax.models import robot_reference as ref
from sensorcal_jax.sim.robot import simulate_robot

# compiled whole, once per shape: op by op, the bias filter's associative scan compiles every slice of every level
# on its own
_odometry_logdensity = jax.jit(rm.odometry_logdensity)


def _model64(log, noise):
    return rm.prepare(log.odometry, log.step, log.sensor, log.z, log.kind, log.n_sensors, noise, dtype=jnp.float64)


@pytest.mark.parametrize("d,T,sigma,rho", [(2, 7, 1.5, 0.8), (3, 5, 0.5, 0.0), (3, 40, 3.0, 0.99), (2, 1, 2.0, 0.5)])
def test_odometry_logdensity_matches_dense_reference(d, T, sigma, rho):
    rng = np.random.default_rng(T)
    u = np.column_stack([rng.normal(0, 0.5, T), rng.uniform(0.1, 2.0, T)] + ([rng.normal(0, 0.3, T)] if d == 3 else []))
    noise = rm.NoiseModel(odo_bias_sd=sigma, odo_bias_corr=rho)
    sd = noise.odometry_sd(u)
    inc = u[..., None] + sd[..., None] * rng.normal(0, 2.0, (T, d, 3))  # 3 chains, residuals beyond wrapping too
    inc[0, 0, 1] += 2 * np.pi
    with jax.enable_x64(True):
        m = rm.prepare(
            u, np.zeros(1, int), np.zeros(1, int), np.array([[1.0, 0.0]]), "range_bearing", 1, noise, dtype=jnp.float64
        )
        got = np.asarray(_odometry_logdensity(jnp.asarray(inc), m))
    want = ref.odometry_logdensity(inc, u, noise)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-9)


def test_zero_bias_is_the_white_model():
    log = simulate_robot(n_sensors=3, n_steps=6, noise="moderate", kind="range_bearing", seed=2)
    assert not log.noise.correlated
    rng = np.random.default_rng(0)
    inc = jnp.asarray(log.odometry[..., None] + 0.05 * rng.normal(size=log.odometry.shape + (4,)))
    with jax.enable_x64(True):
        assert _model64(log, log.noise).odo_bias is None
        white = _odometry_logdensity(inc, _model64(log, log.noise))
        # rho = 0: C = (1 + sigma^2) I, a white noise of sd s sqrt(1 + sigma^2)
        sig = 0.7
        corr = _odometry_logdensity(inc, _model64(log, replace(log.noise, odo_bias_sd=sig)))
    r2 = np.sum(
        ((np.asarray(inc) - log.odometry[..., None]) / log.noise.odometry_sd(log.odometry)[..., None]) ** 2, axis=(0, 1)
    )
    n = log.odometry.size
    np.testing.assert_allclose(
        np.asarray(corr) - np.asarray(white),
        0.5 * r2 * (1 - 1 / (1 + sig**2)) - 0.5 * n * np.log(1 + sig**2),
        rtol=1e-9,
    )


def test_filter_constants_are_stationary_kalman():
    c = ob.filter_constants(500, 2.0, 0.9)
    assert c[0, 0] == pytest.approx(5.0) and c[0, 1] == pytest.approx(0.8)
    assert np.all(np.diff(c[:, 0]) <= 1e-12)  # the innovation variance only falls as the filter learns the bias
    assert np.all(c[:, 0] >= 1.0) and np.all((0 <= c[:, 1]) & (c[:, 1] < 1)) and np.all(c[:, 2] == 0.9)


def test_long_series_is_finite_and_matches_reference():
    """T = 300 (the filter against the 300 x 300 dense covariance): the scan does not drift."""
    T = 300
    rng = np.random.default_rng(1)
    u = np.column_stack([rng.normal(0, 0.2, T), rng.uniform(0.0, 0.2, T)])
    noise = rm.NoiseModel(odo_bias_sd=4.0, odo_bias_corr=0.995)
    inc = u + noise.odometry_sd(u) * (rng.normal(size=(T, 2)) + np.cumsum(rng.normal(0, 0.3, (T, 2)), axis=0))
    with jax.enable_x64(True):
        m = rm.prepare(
            u, np.zeros(1, int), np.zeros(1, int), np.array([[1.0, 0.0]]), "range_bearing", 1, noise, dtype=jnp.float64
        )
        got = float(_odometry_logdensity(jnp.asarray(inc), m))
    assert got == pytest.approx(float(ref.odometry_logdensity(inc, u, noise)), rel=1e-9)


@pytest.mark.parametrize(
    "kw,field",
    [
        ({"odo_bias_sd": -1.0}, "odo_bias_sd"),
        ({"odo_bias_corr": 1.0}, "odo_bias_corr"),
        ({"odo_bias_corr": -0.1}, "odo_bias_corr"),
        ({"odo_bias_sd": float("nan")}, "odo_bias_sd"),
        ({"odo_bias_corr": True}, "odo_bias_corr"),
    ],
)
def test_noise_model_validation(kw, field):
    with pytest.raises(ValueError, match=field):
        rm.NoiseModel(**kw)
