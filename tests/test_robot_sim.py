"""The Ch.7 robot simulator (sensorcal_jax.sim.robot): determinism, shapes, the world it draws, the quasi-random
walk, and the noise of the odometry and the sightings against plain NumPy references."""

import math

import jax
import numpy as np
import pytest

from sensorcal_jax.models.robot import NoiseModel, poses_from_increments
from sensorcal_jax.sim import simulate_robot, simulate_robot_with_world
from sensorcal_jax.sim.planar_graphs import delaunay_edges
from sensorcal_jax.sim.robot import _pathways


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _true_increments(poses):
    """NumPy reference: (T + 1, 3) poses of the d = 2 model -> (T, 2) (rotation, translation)."""
    d = np.diff(poses[:, :2], axis=0)
    direction = np.arctan2(d[:, 1], d[:, 0])
    prev = np.concatenate([[poses[0, 2]], direction[:-1]])
    return np.stack([_wrap(direction - prev), np.hypot(d[:, 0], d[:, 1])], 1)


def _predict(log, world):
    """NumPy reference of the noise-free readings, from the world frame (independent of the start-frame shift)."""
    ids = np.array([int(i) for i in log.sensor_ids])
    m = world.positions[ids][log.sensor]
    s = log.truth_poses[log.step]
    d = m - (s[:, :2] + world.start[:2])
    c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
    if log.kind == "range_bearing":
        return np.stack([np.hypot(d[:, 0], d[:, 1]), _wrap(np.arctan2(d[:, 1], d[:, 0]) - s[:, 2])], 1)
    phi = world.orientations[ids][log.sensor]
    return np.stack([c * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + c * d[:, 1], _wrap(phi - s[:, 2])], 1)


FIELDS = ("odometry", "step", "sensor", "z", "truth_sensors", "truth_poses")


@pytest.mark.parametrize("kind", ["relative_pose", "range_bearing"])
def test_same_seed_same_log_other_seed_other_log(kind):
    a, b, c = (simulate_robot(n_sensors=7, n_steps=25, kind=kind, seed=s) for s in (3, 3, 4))
    for f in FIELDS:
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    assert a.sensor_ids == b.sensor_ids and a.dropped == b.dropped and a.noise == b.noise
    assert not np.array_equal(a.odometry, c.odometry)


@pytest.mark.parametrize("kind,width", [("relative_pose", 3), ("range_bearing", 2)])
def test_shapes_frame_and_world(kind, width):
    log, world = simulate_robot_with_world(n_sensors=9, n_steps=40, noise="low", kind=kind, seed=1)
    T, n = 40, log.n_sensors
    assert log.odometry.shape == (T, 2) and log.z.shape == (T + 1, width) and log.kind == kind
    assert np.array_equal(log.step, np.arange(T + 1))
    assert log.truth_poses.shape == (T + 1, 3) and np.array_equal(log.truth_poses[0], np.zeros(3))
    assert log.truth_sensors.shape == (n, 2) and log.truth_frame == "start"
    assert log.noise == NoiseModel.table7_1("low")
    assert n + log.dropped["sensors_never_sighted"] == 9
    # numbering: order of first sighting; ids are world indices; truth is the world shifted by the start point
    firsts = [int(np.flatnonzero(log.sensor == j)[0]) for j in range(n)]
    assert firsts == sorted(firsts)
    ids = np.array([int(i) for i in log.sensor_ids])
    assert np.array_equal(ids[log.sensor], world.visited) and world.visited[0] == 0
    np.testing.assert_allclose(log.truth_sensors, world.positions[ids] - world.start[:2], rtol=0, atol=1e-12)
    assert np.all((world.positions >= 0) & (world.positions <= 10.0))
    # the robot is in the region (default radius area / 20) of the sensor it sights, at every pose
    dist = np.hypot(*(log.truth_sensors[log.sensor] - log.truth_poses[:, :2]).T)
    assert dist.max() <= 10.0 / 20 + 1e-12
    # pose headings are the directions of travel (d = 2) and the true increments chain to the true path
    with jax.enable_x64(True):
        chained = np.asarray(poses_from_increments(_true_increments(log.truth_poses)))
    np.testing.assert_allclose(chained[:, :2], log.truth_poses[:, :2], atol=1e-9)
    np.testing.assert_allclose(_wrap(chained[:, 2] - log.truth_poses[:, 2]), 0, atol=1e-9)


def test_pathways_are_a_connected_delaunay_subgraph_keeping_extra_edges_at_rate_half():
    import networkx as nx

    kept, extra = 0, 0
    rng = np.random.default_rng(11)
    n_worlds = 300
    for _ in range(n_worlds):
        pos = rng.uniform(0, 10, size=(8, 2))
        cand = {tuple(e) for e in delaunay_edges(pos).tolist()}
        e = _pathways(rng, pos)
        assert {tuple(x) for x in e.tolist()} <= cand
        assert nx.is_connected(nx.Graph(e.tolist())) and len(set(e.ravel())) == 8
        kept += len(e) - 7
        extra += len(cand) - 7
    # each non-tree edge kept with probability 1/2: binomial sd of the rate sqrt(0.25 / extra) (~0.01 here)
    rate, sd = kept / extra, math.sqrt(0.25 / extra)
    assert abs(rate - 0.5) < 4 * sd, (rate, sd)


@pytest.mark.parametrize("seed", range(6))
def test_quasi_random_walk_visits_unvisited_neighbours_first(seed):
    log, world = simulate_robot_with_world(n_sensors=12, n_steps=60, seed=seed)
    nbrs = {i: set() for i in range(12)}
    for a, b in world.edges:
        nbrs[a].add(b)
        nbrs[b].add(a)
    path = world.visited.tolist()
    forced = 0
    for t in range(len(path) - 1):
        cur, nxt, seen = path[t], path[t + 1], set(path[: t + 1])
        assert nxt in nbrs[cur], f"step {t + 1}: {cur} -> {nxt} is not a pathway"
        fresh = nbrs[cur] - seen
        if fresh:
            assert nxt in fresh, f"step {t + 1}: revisited {nxt} while {sorted(fresh)} were unvisited"
            forced += 1
    assert forced >= 1
    # with 60 steps on 12 sensors the walk reached every sensor here; then nothing is dropped
    assert (len(set(path)) == 12) == (log.dropped["sensors_never_sighted"] == 0)


def test_walk_choices_are_uniform_among_the_options():
    """Given the walk so far, the destination is uniform among the unvisited neighbours (or, when there are
    none, among all neighbours): the rank of the choice among its k options is uniform on 0..k-1."""
    counts = {}
    for seed in range(8):
        _, w = simulate_robot_with_world(n_sensors=40, n_steps=150, seed=seed)
        nbrs = {i: set() for i in range(40)}
        for a, b in w.edges:
            nbrs[a].add(int(b))
            nbrs[b].add(int(a))
        path = w.visited.tolist()
        for t in range(len(path) - 1):
            fresh = sorted(nbrs[path[t]] - set(path[: t + 1]))
            options = fresh or sorted(nbrs[path[t]])
            key = ("fresh" if fresh else "revisit", len(options))
            counts.setdefault(key, np.zeros(len(options), int))[options.index(path[t + 1])] += 1
    chi2_999 = {1: 10.8, 2: 13.8, 3: 16.3, 4: 18.5, 5: 20.5, 6: 22.5, 7: 24.3}  # 99.9 % quantiles by dof
    tested = 0
    for (what, k), c in counts.items():
        if k < 2 or c.sum() < 10 * k:
            continue
        expected = c.sum() / k
        chi2 = float(np.sum((c - expected) ** 2 / expected))
        assert chi2 < chi2_999[k - 1], (what, k, c)
        tested += 1
    assert tested >= 4 and {w for (w, k), c in counts.items() if k >= 2 and c.sum() >= 10 * k} == {"fresh", "revisit"}


def test_unreached_sensors_are_dropped_and_counted():
    log, world = simulate_robot_with_world(n_sensors=20, n_steps=3, seed=2)
    assert log.n_sensors == len(set(world.visited.tolist())) <= 4
    assert log.dropped["sensors_never_sighted"] == 20 - log.n_sensors
    assert log.truth_sensors.shape == (log.n_sensors, 2)


def test_min_separation_and_nearest_sensor():
    log, world = simulate_robot_with_world(n_sensors=10, n_steps=40, seed=5, min_separation=1.5, visit_radius=0.5)
    d = np.hypot(*(world.positions[:, None] - world.positions[None]).transpose(2, 0, 1))
    assert d[~np.eye(10, dtype=bool)].min() >= 1.5
    # sensors at least 2 visit radii apart: the sighted sensor is the one nearest the robot
    ids = np.array([int(i) for i in log.sensor_ids])
    robot_world = log.truth_poses[:, :2] + world.start[:2]
    nearest = np.argmin(np.hypot(*(world.positions[None] - robot_world[:, None]).transpose(2, 0, 1)), axis=1)
    assert np.array_equal(nearest, ids[log.sensor])
    with pytest.raises(ValueError, match="min_separation"):
        simulate_robot(n_sensors=30, area=1.0, min_separation=0.9)


@pytest.mark.parametrize(
    "kw,field",
    [
        ({"n_sensors": 1}, "n_sensors"),
        ({"n_steps": 0}, "n_steps"),
        ({"noise": "extreme"}, "noise"),
        ({"noise": 0.1}, "noise"),
        ({"kind": "bearing"}, "kind"),
        ({"area": -1.0}, "area"),
        ({"visit_radius": 0.0}, "visit_radius"),
        ({"seed": 1.5}, "seed"),
        ({"min_separation": float("nan")}, "min_separation"),
    ],
)
def test_bad_arguments(kw, field):
    with pytest.raises(ValueError, match=field):
        simulate_robot(**kw)


def _standard_normal_checks(r, what):
    """Mean, variance and the 1-sd coverage of pooled residuals vs N(0, 1), each within 4 Monte Carlo sd."""
    r = np.asarray(r).ravel()
    N = r.size
    assert abs(r.mean()) < 4 / math.sqrt(N), (what, r.mean())
    assert abs(r.var() - 1) < 4 * math.sqrt(2 / N), (what, r.var())
    p = 0.6826894921370859
    assert abs(np.mean(np.abs(r) < 1) - p) < 4 * math.sqrt(p * (1 - p) / N), what


@pytest.mark.parametrize("level", ["moderate", "high"])
def test_odometry_noise_is_gaussian_with_the_table_sd_of_the_true_motion(level):
    log = simulate_robot(n_sensors=10, n_steps=1500, noise=level, seed=7)
    true = _true_increments(log.truth_poses)
    sd = log.noise.odometry_sd(true)
    r = np.stack([_wrap(log.odometry[:, 0] - true[:, 0]), log.odometry[:, 1] - true[:, 1]], 1) / sd
    _standard_normal_checks(r[:, 0], "rotation")  # N = 1500: mean tol 0.10, var tol 0.15, coverage tol 0.048
    _standard_normal_checks(r[:, 1], "translation")


@pytest.mark.parametrize("kind", ["relative_pose", "range_bearing"])
def test_readings_are_the_truth_plus_the_kind_noise(kind):
    # a visit radius of 2 m makes range redraws (<= 0 readings) negligible: ~ sd^2 / (2 R^2) = 0.1 %
    log, world = simulate_robot_with_world(n_sensors=10, n_steps=1500, kind=kind, seed=8, visit_radius=2.0)
    pred = _predict(log, world)
    diff = log.z - pred
    diff[:, -1] = _wrap(diff[:, -1])
    sd = [log.noise.meas_pos_sd] * (diff.shape[1] - 1) + [log.noise.meas_ang_sd]
    for j in range(diff.shape[1]):
        _standard_normal_checks(diff[:, j] / sd[j], f"{kind} component {j}")
    assert world.range_redraws <= 10


def test_range_readings_stay_positive_and_redraws_are_counted():
    log, world = simulate_robot_with_world(n_sensors=8, n_steps=400, kind="range_bearing", noise="high", seed=9)
    assert np.all(log.z[:, 0] > 0)
    # expected share about sd^2 / (2 R^2) = 0.2^2 / (2 * 0.5^2) = 8 % of 401 sightings (~32, Poisson sd ~6)
    assert 8 <= world.range_redraws <= 80
