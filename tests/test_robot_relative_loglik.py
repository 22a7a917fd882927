"""Fig. 7.12's metric (localization.robot.compare.relative_loglik) against the NumPy reference joint density."""

import numpy as np
import pytest

from sensorcal_jax.localization.robot.compare import rbpf_configurations, relative_loglik
from sensorcal_jax.localization.robot.rbpf import rbpf_localize
from sensorcal_jax.models import robot_reference as ref
from sensorcal_jax.sim.robot import simulate_robot


def test_range_bearing_matches_the_reference_joint():
    log = simulate_robot(n_sensors=3, n_steps=5, noise="moderate", kind="range_bearing", seed=2)
    rng = np.random.default_rng(0)
    S = 4
    poses = log.truth_poses[None] + rng.normal(0, 0.05, (S,) + log.truth_poses.shape)
    poses[:, 0] = 0.0
    sensors = log.truth_sensors[None] + rng.normal(0, 0.1, (S,) + log.truth_sensors.shape)
    got = relative_loglik(log, log.noise, poses, sensors)
    d = log.odometry.shape[1]

    def joint(p, m):
        inc = ref.increments_from_poses(p[..., None], d)[..., 0]
        return float(ref.joint_logdensity(inc[..., None], m[..., None], log, log.noise)[0])

    want = np.array([joint(poses[k], sensors[k]) for k in range(S)]) - joint(log.truth_poses, log.truth_sensors)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-7)
    assert relative_loglik(log, log.noise, log.truth_poses[None], log.truth_sensors[None])[0] == pytest.approx(0.0)


def test_relative_pose_and_rbpf_configurations():
    log = simulate_robot(n_sensors=3, n_steps=6, noise="moderate", kind="relative_pose", seed=1)
    assert relative_loglik(log, log.noise, log.truth_poses[None], log.truth_sensors[None])[0] == pytest.approx(0.0)
    r = rbpf_localize(log, n_particles=200, seed=0)
    paths, sensors = rbpf_configurations(r, 50, seed=0)
    assert paths.shape == (50, log.n_steps + 1, 3) and sensors.shape == (50, log.n_sensors, 2)
    rel = relative_loglik(log, log.noise, paths, sensors)
    assert rel.shape == (50,) and np.all(np.isfinite(rel))


def test_needs_the_truth_and_shapes():
    log = simulate_robot(n_sensors=3, n_steps=4, noise="moderate", kind="range_bearing", seed=0)
    with pytest.raises(ValueError, match="poses must be"):
        relative_loglik(log, log.noise, log.truth_poses, log.truth_sensors)
    from dataclasses import replace

    with pytest.raises(ValueError, match="true path"):
        relative_loglik(replace(log, truth_poses=None), log.noise, log.truth_poses[None], log.truth_sensors[None])
