"""Chains and particles over several devices (``sensorcal_jax.mcmc.sharding``), on CPU.

Each test runs this file as a script in a subprocess with ``XLA_FLAGS=--xla_force_host_platform_device_count=2``
(the flag must be set before JAX starts), which checks ``jax.device_count() == 2``, runs a sampler on a tiny
problem and records whether its state really spans the two devices; the test itself (one device) runs the
same case and asserts that every output is *bitwise* equal.  Why exact equality is the right bound: the
sharded program draws the same random numbers (the keys and shapes are the same, and threefry's values do
not depend on the sharding), every per-chain operation is the same float operation on the same inputs, and
the only cross-chain float reductions (the E-step's burn-in rule, the M-step's pooled sums, the PSLP
selection's spread over particles) are of 2-8 terms, which XLA reduces in the same order on one or two host
devices -- measured: all outputs equal to the last bit.  A difference would be a real change of the
computation, and on a Metropolis chain it does not stay small, so no tolerance is offered.

The cases: ``mcmc.multi_chain.sample_chains`` (4 chains, and 3 chains: not divisible, warned and run
unsharded), the Ch.3 MCEM (``topology.em.infer_topology``, 2 chains), the Ch.6 PSLP particles (the
``localize_batch`` hook: positions (trials, N, 2, particles) split on the trailing particle axis, seen by a spy
on ``pslp._compiled_stage``) and the Ch.7 robot sampler (4 restarts).  The
last three compile a real sampler twice (one and two devices): minutes on 2 shared cores, so they are marked
slow; the default run has the no-op, the two ``sample_chains`` cases and ``SENSORCAL_SHARDING=off``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# ----------------------------------------------------------------------------- the cases (parent and child)


def case_multi_chain(n_chains=4):
    import jax
    import jax.numpy as jnp

    from sensorcal_jax.mcmc import sharding
    from sensorcal_jax.mcmc.multi_chain import sample_chains

    def logp(x):
        return -0.5 * jnp.sum((x - jnp.array([1.0, -2.0])) ** 2 / jnp.array([1.0, 4.0]))

    class S(tuple):  # (position, logdensity); a NamedTuple would do, a tuple keeps the pytree plain
        pass

    def step(key, st):
        x, lp = st
        k1, k2 = jax.random.split(key)
        y = x + 0.8 * jax.random.normal(k1, x.shape)
        ly = logp(y)
        ok = jnp.log(jax.random.uniform(k2)) < ly - lp
        return (jnp.where(ok, y, x), jnp.where(ok, ly, lp)), None

    x0 = jnp.linspace(-3.0, 3.0, 2 * n_chains).reshape(n_chains, 2)
    st0 = (x0, jax.vmap(logp)(x0))
    final, draws, _ = sample_chains(step, jax.random.key(7), st0, 200, thin=2, extract=lambda s: s[0])
    return (
        {"draws": np.asarray(draws), "final": np.asarray(final[0])},
        {
            "final": sharding.is_sharded(final[0]),
            "draws": sharding.is_sharded(draws),
            "devices": len(final[0].sharding.device_set),
        },
    )


def case_topology():
    from sensorcal_jax.mcmc import sharding
    from sensorcal_jax.sim.planar_graphs import random_planar_graph
    from sensorcal_jax.sim.traffic import graph_from_undirected, simulate_traffic
    from sensorcal_jax.topology import em

    rng = np.random.default_rng(0)
    pos, und = random_planar_graph(7, edge_ratio=2.0, rng=rng)
    tr = simulate_traffic(graph_from_undirected(pos * 100.0, und), 3, 300, rng=rng)
    seen, orig = [], em._batch_iteration

    def spy(key, owner, *a, **k):
        seen.append((sharding.is_sharded(owner), len(owner.sharding.device_set)))
        out = orig(key, owner, *a, **k)
        seen.append((sharding.is_sharded(out[-1]), len(out[-1].sharding.device_set)))  # the next owner
        return out

    em._batch_iteration = spy
    try:
        r = em.infer_topology(tr, 3, -7.0, K=5, seed=1, max_iter=2, n_chains=2)
    finally:
        em._batch_iteration = orig
    arrays = {
        "A": r.theta.A,
        "mu": r.theta.mu,
        "sd": r.theta.sd,
        "samples": r.samples,
        "n_burnin": np.array([h["n_burnin"] for h in r.history]),
        "change": np.array([h["change"] for h in r.history]),
    }
    return arrays, {
        "owner_in": [s for s, _ in seen[0::2]],
        "owner_out": [s for s, _ in seen[1::2]],
        "devices": seen[0][1],
    }


def case_pslp():
    from sensorcal_jax.localization.range import pslp
    from sensorcal_jax.mcmc import sharding
    from sensorcal_jax.models.range import MeasurementModel
    from sensorcal_jax.sim import simulate_range_network

    seen, orig = [], pslp._compiled_stage

    def compiled_stage(*a, **k):  # a spy: how the positions the stage program receives are placed
        fn = orig(*a, **k)

        def staged(keys, pos, *rest):
            seen.append((sharding.is_sharded(pos), len(pos.sharding.device_set)))
            return fn(keys, pos, *rest)

        return staged

    model = MeasurementModel()
    probs = [
        simulate_range_network(seed=s, n_sensors=8, n_beacons=4, sensing_range=None, measurement=model) for s in (3, 4)
    ]
    st = pslp.PSLPSettings(
        n_particles=4,
        sensors_per_iteration=4,
        sweeps_per_stage=12,
        final_sweeps=12,
        n_draws=4,
        thin=2,
        tune_windows=1,
        tune_window_sweeps=4,
    )
    pslp._compiled_stage = compiled_stage
    try:
        posts = pslp.localize_batch(probs, model, st, seed=5, progress=False)
    finally:
        pslp._compiled_stage = orig
    arrays = {f"samples{t}": p.samples for t, p in enumerate(posts)}
    arrays.update({f"scales{t}": p.scales for t, p in enumerate(posts)})
    arrays["history"] = np.stack([h["positions"] for h in posts[0].stage_history])
    return arrays, {"pos": [s for s, _ in seen], "devices": seen[0][1] if seen else 0}


def case_robot():
    from sensorcal_jax.localization.robot import sampler as robot
    from sensorcal_jax.localization.robot.sampler import RobotSettings, localize_robot
    from sensorcal_jax.mcmc import sharding
    from sensorcal_jax.sim import simulate_robot

    log = simulate_robot(n_sensors=2, n_steps=3, noise="moderate", kind="relative_pose", seed=0)
    seen, orig = [], robot.runner.warm_up

    def spy(kernel, key, state, *a, **k):
        seen.append((sharding.is_sharded(state.position), len(state.position.sharding.device_set)))
        return orig(kernel, key, state, *a, **k)

    robot.runner.warm_up = spy
    try:
        post = localize_robot(
            log, RobotSettings(chunk_draws=50, max_draws=50, n_restarts=4, tune_windows=2, map_steps=200), seed=3
        )
    finally:
        robot.runner.warm_up = orig
    return (
        {
            "sensor": post.sensor_samples,
            "pose": post.pose_samples,
            "scales": post.scales,
            "acceptance": post.acceptance,
        },
        {"state": [s for s, _ in seen], "devices": seen[0][1]},
    )


CASES = {
    "multi_chain": case_multi_chain,
    "multi_chain3": lambda: case_multi_chain(3),
    "topology": case_topology,
    "pslp": case_pslp,
    "robot": case_robot,
}


# ----------------------------------------------------------------------------- parent side


def _start_child(case, tmp_path, **env_extra):
    out = str(tmp_path / f"{case}.npz")
    env = {k: v for k, v in os.environ.items() if k != "SENSORCAL_SHARDING"}  # only what the test sets
    env.update(
        # the parent's compile flags too (tests/conftest.py's cheap pipeline): the comparison is bit for bit
        XLA_FLAGS=" ".join(os.environ.get("XLA_FLAGS", "").split() + ["--xla_force_host_platform_device_count=2"]),
        JAX_PLATFORMS="cpu",
        PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""),
        **env_extra,
    )
    p = subprocess.Popen(
        [sys.executable, os.path.abspath(__file__), case, out],
        env=env,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    return p, out


def _finish_child(p, out, timeout=600):
    so, se = p.communicate(timeout=timeout)
    assert p.returncode == 0, f"child failed ({p.returncode}):\n{so}\n{se[-4000:]}"
    info = json.loads(so.strip().splitlines()[-1])
    with np.load(out) as z:
        arrays = {k: z[k] for k in z.files}
    return arrays, info, se


def _run(case, tmp_path, **env_extra):
    """(child's arrays, child's info, child's stderr), and this process' (one device) arrays of the case."""
    import jax

    assert jax.device_count() == 1, "the parent must be the single-device run"
    p, out = _start_child(case, tmp_path, **env_extra)  # the child compiles while the parent does (2 cores)
    try:
        single, _ = CASES[case]()
    except BaseException:
        p.kill()
        raise
    return (*_finish_child(p, out), single)


def _assert_equal(sharded, single):
    assert sorted(sharded) == sorted(single)
    for k in single:
        a, b = np.asarray(single[k]), np.asarray(sharded[k])
        assert a.shape == b.shape and a.dtype == b.dtype, k
        assert np.array_equal(a, b, equal_nan=True), (
            f"{k}: sharded differs from single-device, max |diff| {np.nanmax(np.abs(a.astype(float) - b)):.3g}"
        )


def test_shard_axis_is_a_noop_on_one_device(monkeypatch):
    import jax.numpy as jnp

    from sensorcal_jax.mcmc import sharding

    x = {"a": jnp.ones((3, 4)), "b": jnp.zeros(4)}
    assert sharding.device_mesh() is None
    y = sharding.shard_axis(x, -1)
    assert y is x and not sharding.is_sharded(y["a"])
    monkeypatch.setattr(sharding, "n_devices", lambda: 2)  # the axis check, as with several devices
    with pytest.raises(ValueError, match="no axis 5"):
        sharding.shard_axis(np.ones(3), 5)


def test_multi_chain_sharded_equals_single_device(tmp_path):
    sharded, info, _, single = _run("multi_chain", tmp_path)
    assert info["device_count"] == 2 and info["devices"] == 2
    assert info["final"] and info["draws"], info  # the chains (and what the scan made of them) span 2 devices
    _assert_equal(sharded, single)


def test_multi_chain_not_divisible_warns_and_runs_unsharded(tmp_path):
    sharded, info, err, single = _run("multi_chain3", tmp_path)
    assert info["device_count"] == 2
    assert not info["final"] and info["devices"] == 1
    assert "not divisible by the 2 devices; not sharded" in err
    _assert_equal(sharded, single)


def test_sharding_off_in_the_environment(tmp_path):
    sharded, info, _, single = _run("multi_chain", tmp_path, SENSORCAL_SHARDING="off")
    assert info["device_count"] == 2
    assert not info["final"] and info["devices"] == 1, info
    _assert_equal(sharded, single)


@pytest.mark.slow  # two compilations of the sampler: minutes on 2 shared cores
def test_topology_mcem_chains_sharded_equals_single_device(tmp_path):
    sharded, info, _, single = _run("topology", tmp_path)
    assert info["device_count"] == 2 and info["devices"] == 2
    assert all(info["owner_in"]) and all(info["owner_out"]) and len(info["owner_in"]) == 2, info
    _assert_equal(sharded, single)


@pytest.mark.slow  # two compilations of the sampler: minutes on 2 shared cores
def test_pslp_particles_sharded_equals_single_device(tmp_path):
    sharded, info, _, single = _run("pslp", tmp_path)
    assert info["device_count"] == 2 and info["devices"] == 2
    assert info["pos"] and all(info["pos"]), info
    _assert_equal(sharded, single)


@pytest.mark.slow
def test_robot_restarts_sharded_equals_single_device(tmp_path):
    sharded, info, _, single = _run("robot", tmp_path)
    assert info["device_count"] == 2 and info["devices"] == 2
    assert info["state"] == [True], info
    _assert_equal(sharded, single)


# ----------------------------------------------------------------------------- child side

if __name__ == "__main__":
    import jax

    case, out = sys.argv[1], sys.argv[2]
    assert jax.device_count() == 2, jax.devices()
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        arrays, info = CASES[case]()
    np.savez(out, **arrays)
    info = dict(info, device_count=jax.device_count(), seconds=time.perf_counter() - t0)
    print(json.dumps(info, default=lambda o: o.item() if hasattr(o, "item") else bool(o)))
