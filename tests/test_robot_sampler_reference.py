"""The Ch.7 default sampler kernel (localization.robot.sampler._kernel: odometry-blocked, Rao-Blackwellized single-site
sweep in shuffled order, then 10 whole-path block moves) against its plain NumPy reference
(localization.robot.sampler_reference), fed the same random numbers: the JAX step draws them from its key with
``single_site.sweep_randomness`` and ``block.block_noise`` (the sweep gets the first half of ``split(key)``, the
block moves the second, as ``block.sweep_then_block``), and the reference replays them.  float64 throughout."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sensorcal_jax.localization.robot import sampler_reference as sref
from sensorcal_jax.localization.robot.sampler import RobotSettings, _kernel, build_target
from sensorcal_jax.mcmc import block
from sensorcal_jax.mcmc.single_site import sweep_randomness
from sensorcal_jax.models import robot as rm
from sensorcal_jax.models import robot_reference as ref
from sensorcal_jax.sim import simulate_robot

NOISE = rm.NoiseModel.table7_1("moderate")


def _random_log(d, kind, seed, T=5, n=2):
    """A random log with d-component odometry (the simulator makes d = 2 only) and a sighting at every pose."""
    rng = np.random.default_rng(seed)
    u = np.column_stack([rng.normal(0, 0.7, T), rng.uniform(0.5, 2.0, T)] + ([rng.normal(0, 0.5, T)] if d == 3 else []))
    step, sensor = np.arange(T + 1), np.arange(T + 1) % n
    sdim = 3 if kind == "relative_pose" else 2
    truth = np.column_stack([rng.uniform(-2, 4, (n, 2)), rng.uniform(-3, 3, n)])[:, :sdim]
    z = ref.predict_measurement(ref.poses_from_increments(u), truth, step, sensor, kind)
    return ref.RefData(u, step, sensor, z + rng.normal(0, 0.05, z.shape), kind, n)


CASES = {
    "sim_relative_pose_d2": lambda: simulate_robot(
        n_sensors=3, n_steps=6, noise="moderate", kind="relative_pose", seed=1
    ),
    "random_range_bearing_d3": lambda: _random_log(3, "range_bearing", seed=2),
}


@partial(jax.jit, static_argnums=(1, 2, 3, 4))
def _randomness(key, T, d, C, n_moves):
    k1, k2 = jax.random.split(key)
    r = sweep_randomness(k1, jnp.arange(T, dtype=jnp.int32), d, (C,), "shuffle", jnp.float64)
    b = block.block_noise(k2, n_moves, T * d, (C,), jnp.float64)
    return r.site, r.noise, r.log_u, b.eps, b.log_u


def _replay_randomness(key, T, d, C, n_moves):
    """The random numbers the default kernel draws from ``key``, as NumPy arrays for the reference."""
    return sref.KernelRandomness(*(np.asarray(x) for x in _randomness(key, T, d, C, n_moves)))


def _default_kernel(settings):
    """The sampler's default kernel on a dense Laplace: a sweep, then the block random-walk moves."""
    return jax.jit(_kernel(settings, "sweep+rw")[0])


@pytest.mark.parametrize("case", sorted(CASES))
def test_jax_kernel_equals_numpy_reference(case):
    log = CASES[case]()
    T, d = np.shape(log.odometry)
    C, n_steps = 3, 3
    settings = RobotSettings()
    rng = np.random.default_rng(7)
    with jax.enable_x64(True):
        model = rm.prepare(log.odometry, log.step, log.sensor, log.z, log.kind, log.n_sensors, NOISE, dtype=jnp.float64)
        target = build_target(model)
        kernel = _default_kernel(settings)
        A = rng.standard_normal((T * d, T * d))
        S = 0.3 * np.linalg.cholesky(A @ A.T / (T * d) + np.eye(T * d))
        scales = np.r_[rng.uniform(0.2, 1.2, T), 0.25]
        params = (jnp.asarray(scales), (model, jnp.asarray(S)))
        w = 0.3 * rng.standard_normal((T, d, C))
        state = jax.jit(target.algorithm.init)(jnp.asarray(w))
        lp = sref.logdensity(w, log, NOISE)
        np.testing.assert_allclose(np.asarray(state.logdensity), lp, rtol=1e-10)
        n_acc = n_bacc = 0
        for s in range(n_steps):
            key = jax.random.PRNGKey(100 + s)
            state, (sinfo, binfo) = kernel(key, state, params)
            rnd = _replay_randomness(key, T, d, C, settings.block_moves)
            assert sorted(rnd.order.tolist()) == list(range(T))  # a shuffled round over every increment
            w, lp, acc, bacc = sref.kernel_step(w, lp, log, NOISE, scales, rnd, S)
            np.testing.assert_allclose(np.asarray(state.position), w, rtol=1e-9, atol=1e-11)
            np.testing.assert_allclose(np.asarray(state.logdensity), lp, rtol=1e-9)
            site_acc = np.zeros((T, C), bool)
            site_acc[rnd.order] = acc  # each site is visited once: its accept decision
            np.testing.assert_array_equal(np.asarray(sinfo.accepted[0]), site_acc.astype(float))
            np.testing.assert_array_equal(np.asarray(sinfo.proposed[0]), np.ones((T, C)))
            np.testing.assert_array_equal(np.asarray(binfo.accepted[0]), bacc.sum(0))
            n_acc, n_bacc = n_acc + acc.sum(), n_bacc + bacc.sum()
        # both outcomes occur, so the comparison covers accepts and rejects of both move kinds (the block moves'
        # decisions are checked through their count and the positions they leave, which a different sequence of
        # decisions with the same count would change)
        assert 0 < n_acc < n_steps * T * C and 0 < n_bacc < n_steps * settings.block_moves * C, (n_acc, n_bacc)


def test_reference_input_errors():
    log = _random_log(2, "relative_pose", seed=0, T=3)
    w = np.zeros((3, 2, 2))
    rnd = sref.draw_randomness(np.random.default_rng(0), 3, 2, 2, n_moves=2)
    with pytest.raises(ValueError, match="w must have shape"):
        sref.sweep(np.zeros((3, 2)), None, log, NOISE, np.ones(3), rnd.order, rnd.eps, rnd.log_u)
    with pytest.raises(ValueError, match="eps must have shape"):
        sref.sweep(w, None, log, NOISE, np.ones(3), rnd.order, rnd.eps[:, :1], rnd.log_u)
    with pytest.raises(ValueError, match="order holds sites outside"):
        sref.sweep(w, None, log, NOISE, np.ones(3), np.array([0, 1, 3]), rnd.eps, rnd.log_u)
    with pytest.raises(ValueError, match="sqrt_cov must have shape"):
        sref.block_moves(w, None, log, NOISE, np.eye(5), 1.0, rnd.block_eps, rnd.block_log_u)
    with pytest.raises(ValueError, match="scales of length T \\+ 1"):
        sref.kernel_step(w, None, log, NOISE, np.ones(3), rnd, np.eye(6))
    out = sref.kernel_step(w, None, log, NOISE, np.ones(4), rnd, np.eye(6))
    assert out[2].shape == (3, 2) and out[3].shape == (2, 2)
    assert np.all(w == 0)  # the caller's array is not modified
