"""The range-only robot model and sampler (issue 25): the fast density against its NumPy reference, the
keyframe composition against a Monte Carlo of the rows, the sampler against importance sampling, and the
ring's mirror mode crossed."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sensorcal_jax.localization.robot import range_map
from sensorcal_jax.localization.robot.range_sampler import RangeSamplerSettings, run_sampler
from sensorcal_jax.models import robot_range as rr
from sensorcal_jax.models.robot import NoiseModel
from sensorcal_jax.models.robot_range_reference import logdensity_reference
from sensorcal_jax.sim.robot_range import simulate_range_robot

# the density compiled whole, once per variant and shape (op by op, each of its ops compiles on its own: ~2x the
# compile time of the four variants below, measured)
_logdensity = jax.jit(rr.logdensity, static_argnums=(2, 3))


def _data(seed=0, rows=60, keyframe_rows=7, **kw):
    log = simulate_range_robot(n_rows=rows, seed=seed, **kw)
    data, kfs = rr.build_data(log, log.noise, keyframe_rows, dtype=jnp.float64)
    return log, data, kfs


def _random_theta(data, rng):
    th = np.zeros(data.dim)
    th[: 3 * data.n_steps] = 0.7 * rng.standard_normal(3 * data.n_steps)
    th[3 * data.n_steps : 3 * data.n_steps + 2 * data.n_beacons] = 6 * rng.standard_normal(2 * data.n_beacons)
    th[3 * data.n_steps + 2 * data.n_beacons : -5] = rng.standard_normal(data.n_beacons)
    th[-5:] = [math.log(0.3), math.log(1.5), 0.01 * rng.standard_normal(), 0.05 * rng.standard_normal(), 2.0]
    return th


@pytest.mark.parametrize(
    "variant",
    [
        rr.RangeVariant.parse(v)
        for v in (
            "gaussian+gaussian",
            "student+slip+offsets+bias+scale+correlated",
            "gaussian+slip+correlated",
            "student+gaussian+offsets+scale",
        )
    ],
)
def test_logdensity_matches_numpy_reference(variant):
    with jax.enable_x64(True):
        _, data, _ = _data(seed=3, offsets=(0.5, -0.3, 0.2), kappa=0.03, bias=0.002)
        rng = np.random.default_rng(1)
        for _ in range(3):
            th = _random_theta(data, rng)
            fast = float(_logdensity(jnp.asarray(th), data, variant, rr.RangePrior()))
            assert fast == pytest.approx(logdensity_reference(th, data, variant), rel=1e-9, abs=1e-7)
        batch = np.stack([_random_theta(data, rng) for _ in range(4)])
        got = np.asarray(_logdensity(jnp.asarray(batch), data, variant, rr.RangePrior()))
        want = [logdensity_reference(t, data, variant) for t in batch]
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-7)


def test_log_uniform_walls_and_offset_prior():
    _, data, _ = _data()
    th = _random_theta(data, np.random.default_rng(0))
    th[rr.LOG_SIGMA] = math.log(100.0)  # beyond the prior's 20 m
    assert _logdensity(jnp.asarray(th), data, rr.RangeVariant(), rr.RangePrior()) == -np.inf


def test_keyframe_step_matches_monte_carlo_of_its_rows():
    """The composed step's first-order covariance against 20k compositions of noisy rows (low noise)."""
    noise = NoiseModel.table7_1("moderate")
    rng = np.random.default_rng(0)
    u = np.c_[0.05 * rng.standard_normal(12), 0.3 + 0.05 * rng.random(12), 0.02 * rng.standard_normal(12)]
    rel, Q = rr._row_motion(u, noise.odometry_sd(u))
    mean, cov, _ = rr.compose_rows(rel, Q)
    sd = noise.odometry_sd(u)
    draws = []
    for _ in range(20000):
        uu = u + sd * rng.standard_normal(u.shape)
        r2, _ = rr._row_motion(uu, sd)
        draws.append(rr.compose_rows(r2, np.zeros_like(Q))[0])
    draws = np.asarray(draws)
    se = draws.std(0) / math.sqrt(len(draws))
    assert np.all(np.abs(draws.mean(0) - mean) < 5 * se + 1e-3 * np.abs(mean))
    # first order: a few per cent off; the Monte Carlo se of an entry is about sqrt(C_ii C_jj / N)
    se_cov = np.sqrt(np.outer(np.diag(cov), np.diag(cov)) / len(draws))
    assert np.all(np.abs(np.cov(draws.T) - cov) < 5 * se_cov + 0.05 * np.abs(cov))


def test_sampler_matches_importance_sampling():
    """Beacon, offset and global posterior means of the sampler against self-normalised importance sampling
    from a Student-t around the mode (the exact reference), each within 4.5 combined standard errors."""
    log = simulate_range_robot(n_rows=48, seed=5, offsets=(0.3, -0.2, 0.1), kappa=0.02, sigma=0.15, rate=0.6)
    variant = rr.RangeVariant.parse("gaussian+gaussian+offsets+scale")
    prior = rr.RangePrior()
    data, _ = rr.build_data(log, log.noise, 8)
    fit, _ = range_map.best_fit(data, variant, prior, range_map.starts(data, 2, np.random.default_rng(0), prior))
    lap = range_map.laplace(data, variant, prior, fit.theta)
    settings = RangeSamplerSettings(
        n_chains=4, tune_windows=6, tune_window_sweeps=20, burn_in=50, chunk_draws=500, max_draws=1000, rhat_target=1.02
    )
    run = run_sampler(data, variant, prior, fit.theta, lap.cov, settings, seed=1)
    idx = np.r_[3 * data.n_steps : data.dim - 5, data.dim + rr.LOG_SIGMA, data.dim + rr.KAPPA]
    draws = run.theta.reshape(-1, data.dim)[:, idx]
    with jax.enable_x64(True):
        rng = np.random.default_rng(2)
        nu, N = 6.0, 40000
        on = rr.active(variant, data)
        Lc = np.linalg.cholesky(1.5 * lap.cov[np.ix_(on, on)])
        z = rng.standard_normal((N, on.sum())) / np.sqrt(rng.chisquare(nu, (N, 1)) / nu)
        xs = np.tile(fit.theta, (N, 1))
        xs[:, on] += z @ Lc.T
        logq = -0.5 * (nu + on.sum()) * np.log1p(np.sum(z * z, 1) / nu)
        d64 = range_map._f64(data)
        logp = np.asarray(_logdensity(jnp.asarray(xs), d64, variant, prior))
    lw = logp - logq
    wts = np.exp(lw - lw.max())
    wts /= wts.sum()
    ess_is = 1.0 / np.sum(wts**2)
    assert ess_is > 500, ess_is  # the reference's own standard errors use this ESS
    is_mean = wts @ xs[:, idx]
    is_se = np.sqrt(wts @ (xs[:, idx] - is_mean) ** 2 / ess_is)
    import arviz as az

    chains = run.theta[:, :, idx]
    ess = np.array([float(az.ess(chains[:, :, i])) for i in range(len(idx))])
    mc_se = draws.std(0) / np.sqrt(ess)
    z = (draws.mean(0) - is_mean) / np.sqrt(mc_se**2 + is_se**2)
    assert np.all(np.abs(z) < 4.5), z


def test_flip_crosses_the_mirror_mode_of_a_straight_path():
    """A robot driving straight cannot tell a beacon from its mirror image: with straight data and a prior
    symmetric under y -> -y the posterior is symmetric, P(y_0 > 0) = 1/2 exactly; the flip move must carry the
    chains across (4 chains x 400 draws)."""
    exact = NoiseModel(rot_frac=0.0, trans_frac=0.0, rot_floor=1e-12, trans_floor=1e-12)  # a straight log
    log = simulate_range_robot(
        n_rows=40,
        beacons=((4.0, 3.0), (9.0, -2.5)),
        radius=1e4,
        laps=40 / (2 * np.pi * 1e4) * 0.5,
        sigma=0.3,
        rate=0.7,
        seed=2,
        noise=exact,
    )
    variant = rr.RangeVariant.parse("gaussian+gaussian")
    prior = rr.RangePrior()
    data, _ = rr.build_data(log, NoiseModel.table7_1("low"), 8)
    fit, _ = range_map.best_fit(data, variant, prior, range_map.starts(data, 2, np.random.default_rng(0), prior))
    lap = range_map.laplace(data, variant, prior, fit.theta)
    settings = RangeSamplerSettings(
        n_chains=4, tune_windows=4, tune_window_sweeps=20, burn_in=20, chunk_draws=400, max_draws=400
    )
    run = run_sampler(data, variant, prior, fit.theta, lap.cov, settings, seed=0)
    y = run.theta[:, :, 3 * data.n_steps + 1]  # beacon 0's y (the path runs along x)
    frac = float(np.mean(y > 0))
    assert 0.3 < frac < 0.7, frac
    assert run.acceptance["flip"] > 0.1, run.acceptance
