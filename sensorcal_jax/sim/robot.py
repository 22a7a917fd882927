"""Robot-assisted localization simulator (thesis Ch.7 §5.1): a robot's odometry and sightings in a sensor network.

The world (thesis §5.1 and Figure 7.7):

* ``n_sensors`` sensors uniform in ``[0, area]^2`` (redrawn one at a time while closer than
  ``min_separation`` to an earlier one); for ``kind="relative_pose"`` each also has an orientation
  uniform in ``[-pi, pi)`` (kept in the world, not in the log: ``truth_sensors`` is (n, 2)).
* Pathways: a connected sub-graph of the Delaunay triangulation.  *Our choice* (the thesis says only
  "a sub-graph"): a uniformly random spanning tree order (Kruskal on a random edge order, as in
  :mod:`sensorcal_jax.sim.planar_graphs`) plus each other Delaunay edge independently with
  probability 1/2 (drawn as a Binomial count of the remaining edges in the same random order, which
  is the same distribution).
* The robot starts at a point uniform within ``visit_radius`` of sensor 0, heading 0 (the world's x
  axis).  Each step it picks a destination by the quasi-random walk (uniformly among the current
  sensor's *unvisited* neighbours, else uniformly among all its neighbours), draws a point uniform
  in the disc of radius ``visit_radius`` (default ``area / 20``) about it, rotates to face that point
  and translates there: the true increment is ``(rotation, translation)`` with ``rotation =
  wrap(direction - heading)`` (d = 2, the thesis' model).
* Odometry ``u_t = true_t + N(0, sd_t^2)`` per component with ``sd = frac * |true| + floor``
  (:class:`~sensorcal_jax.models.robot.NoiseModel`; a string is ``NoiseModel.table7_1(level)``).
  The measured rotation is not re-wrapped (``u - true`` is exactly the drawn noise).
* At every pose (pose 0 included, so a T-step log has T + 1 sightings) the robot sights the sensor
  whose region it is in, i.e. the walk's current sensor (the thesis' "sensor located nearest the
  region occupied by the robot"; it is also the sensor nearest the robot whenever the sensors are at
  least ``2 * visit_radius`` apart).  The noise-free reading is
  :func:`sensorcal_jax.models.robot.predict_measurement` (float64), plus Gaussian noise with the
  kind's sd; angles are wrapped to ``[-pi, pi)``.  A range reading drawn <= 0 (possible when the robot
  stops within a few sd of the sensor) has its range noise redrawn until positive (a truncated
  Gaussian; ``world.range_redraws`` counts them; about ``pos_sd^2 / (2 visit_radius^2)`` of the
  sightings, 2 % at the moderate level and default radius).
* Truth is in the start frame (``truth_frame="start"``): pose 0 is ``(0, 0, 0)``.  Since the start
  heading is 0 the start frame is the world translated by the start point.  Sensors the walk never
  reached are dropped (``dropped["sensors_never_sighted"]``); the kept sensors are numbered in order of
  first sighting (as the folder format numbers them) and ``sensor_ids`` are their world indices as
  strings, so ``world.positions[int(log.sensor_ids[i])]`` is sensor ``i``.

Same ``seed``, same log (one ``numpy.random.default_rng(seed)`` drives everything).
"""

from __future__ import annotations

import inspect
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..io.robot import RobotLog
from ..models.robot import RB_KINDS as KINDS
from ..models.robot import NoiseModel, predict_measurement, prepare
from .planar_graphs import delaunay_edges, spanning_subgraph

__all__ = ["RobotWorld", "simulate_robot", "simulate_robot_with_world"]


class RobotWorld(NamedTuple):
    """What the simulator knows beyond the log, in the world frame."""

    positions: np.ndarray  # (n_sensors, 2) every sensor, kept or not
    orientations: np.ndarray  # (n_sensors,) in [-pi, pi) (drawn for both kinds; used by relative_pose)
    edges: np.ndarray  # (m, 2) pathway edges i < j, rows sorted
    visited: np.ndarray  # (T + 1,) world index of the sensor sighted at each pose (visited[0] = 0)
    start: np.ndarray  # (3,) the start pose in the world frame (heading 0)
    range_redraws: int  # range readings redrawn because they came out <= 0


def _wrap(a):
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def _positive(name, v, allow_none=True):
    if v is None and allow_none:
        return None
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, float, np.integer, np.floating))
        or not math.isfinite(v)
        or v <= 0
    ):
        raise ValueError(f"{name} must be a positive finite number{' or None' if allow_none else ''}, got {v!r}")
    return float(v)


def _disc_point(rng, centre, radius):
    r, a = radius * math.sqrt(rng.uniform()), rng.uniform(-math.pi, math.pi)
    return centre + r * np.array([math.cos(a), math.sin(a)])


def _sensor_positions(rng, n, area, min_sep, max_tries=10_000):
    pos = np.empty((n, 2))
    for i in range(n):
        for _ in range(max_tries):
            p = rng.uniform(0.0, area, size=2)
            if min_sep is None or i == 0 or np.min(np.hypot(*(pos[:i] - p).T)) >= min_sep:
                pos[i] = p
                break
        else:
            raise ValueError(
                f"min_separation = {min_sep} too large: could not place sensor {i} of {n} in a "
                f"{area} x {area} area after {max_tries} draws"
            )
    return pos


def _pathways(rng, pos):
    cand = delaunay_edges(pos)
    n = len(pos)
    extra = int(rng.binomial(len(cand) - (n - 1), 0.5))
    return spanning_subgraph(n, cand, n - 1 + extra, rng)


def _readings(poses, sensors, step, sensor, kind, noise):
    """Noise-free readings through the model's predict_measurement, in float64."""
    width = 2 if kind == "range_bearing" else 3
    with jax.enable_x64(True):
        dummy = np.ones((len(step), width))
        model = prepare(
            np.zeros((poses.shape[0] - 1, 2)), step, sensor, dummy, kind, len(sensors), noise, dtype=jnp.float64
        )
        return np.asarray(predict_measurement(jnp.asarray(poses), jnp.asarray(sensors), model), float)


def _check_arguments(n_sensors, n_steps, noise, kind, area, seed, min_separation, visit_radius):
    """The simulator's arguments checked: (noise model, area, min separation or None, visit radius)."""
    if isinstance(n_sensors, bool) or not isinstance(n_sensors, (int, np.integer)) or n_sensors < 2:
        raise ValueError(f"n_sensors must be an integer >= 2 (the robot needs a neighbour), got {n_sensors!r}")
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")
    if isinstance(noise, str):
        noise = NoiseModel.table7_1(noise)
    elif not isinstance(noise, NoiseModel):
        raise ValueError(f"noise must be 'low', 'moderate', 'high' or a NoiseModel, got {noise!r}")
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    area = _positive("area", area, allow_none=False)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    min_sep = _positive("min_separation", min_separation)
    radius = _positive("visit_radius", visit_radius)
    return noise, area, min_sep, area / 20.0 if radius is None else radius


def _walk(rng, pos, edges, radius, T):
    """The robot's T moves along the pathways from a point near sensor 0, to a fresh neighbour when there is
    one: (start (2,), visited sensors (T + 1), world poses (x, y, heading) (T + 1), true increments (T, 2))."""
    nbrs = [[] for _ in range(len(pos))]
    for a, b in edges:
        nbrs[a].append(int(b))
        nbrs[b].append(int(a))
    start_xy = _disc_point(rng, pos[0], radius)
    xy, heading = start_xy.copy(), 0.0
    visited, seen = [0], {0}
    world_poses = [(xy[0], xy[1], 0.0)]
    true_inc = np.empty((T, 2))
    for t in range(T):
        cur = visited[-1]
        fresh = [j for j in nbrs[cur] if j not in seen]
        options = fresh if fresh else nbrs[cur]
        dest = options[int(rng.integers(len(options)))]
        target = _disc_point(rng, pos[dest], radius)
        d = target - xy
        direction = math.atan2(d[1], d[0])
        true_inc[t] = (float(_wrap(direction - heading)), math.hypot(d[0], d[1]))
        heading, xy = direction, target
        visited.append(dest)
        seen.add(dest)
        world_poses.append((xy[0], xy[1], heading))
    return start_xy, visited, world_poses, true_inc


def _noisy(rng, clean, kind, noise):
    """The readings with measurement noise, and the number of range errors redrawn (a range must be > 0)."""
    K = len(clean)
    if kind == "relative_pose":
        z = clean + np.column_stack(
            [noise.meas_pos_sd * rng.standard_normal((K, 2)), noise.meas_ang_sd * rng.standard_normal(K)]
        )
        z[:, 2] = _wrap(z[:, 2])
        return z, 0
    e_r = noise.meas_pos_sd * rng.standard_normal(K)
    e_b = noise.meas_ang_sd * rng.standard_normal(K)
    redraws = 0
    for k in range(K):
        while clean[k, 0] + e_r[k] <= 0:
            e_r[k] = noise.meas_pos_sd * rng.standard_normal()
            redraws += 1
    return np.column_stack([clean[:, 0] + e_r, _wrap(clean[:, 1] + e_b)]), redraws


def simulate_robot_with_world(
    n_sensors: int = 6,
    n_steps: int = 50,
    noise: str | NoiseModel = "moderate",
    kind: str = "relative_pose",
    area: float = 10.0,
    seed: int = 0,
    min_separation: float | None = None,
    visit_radius: float | None = None,
) -> tuple[RobotLog, RobotWorld]:
    """The simulated log and its world (see the module docstring)."""
    noise, area, min_sep, radius = _check_arguments(
        n_sensors, n_steps, noise, kind, area, seed, min_separation, visit_radius
    )
    n, T = int(n_sensors), int(n_steps)
    rng = np.random.default_rng(int(seed))

    pos = _sensor_positions(rng, n, area, min_sep)
    phi = rng.uniform(-np.pi, np.pi, size=n)
    edges = _pathways(rng, pos)
    start_xy, visited, world_poses, true_inc = _walk(rng, pos, edges, radius, T)
    sd = noise.odometry_sd(true_inc)
    odometry = true_inc + sd * rng.standard_normal((T, 2))

    kept = np.array(list(dict.fromkeys(visited)))  # sensors in order of first sighting
    remap = -np.ones(n, int)
    remap[kept] = np.arange(len(kept))
    step = np.arange(T + 1)
    sensor = remap[np.array(visited)]
    poses = np.array(world_poses)
    poses[:, :2] -= start_xy
    poses[:, 2] = _wrap(poses[:, 2])
    sensors_start = pos[kept] - start_xy
    sensors_in = np.column_stack([sensors_start, phi[kept]]) if kind == "relative_pose" else sensors_start
    z, redraws = _noisy(rng, _readings(poses, sensors_in, step, sensor, kind, noise), kind, noise)
    log = RobotLog(
        odometry=odometry,
        step=step,
        sensor=sensor,
        z=z,
        kind=kind,
        sensor_ids=tuple(str(i) for i in kept),
        truth_sensors=sensors_start,
        truth_frame="start",
        truth_poses=poses,
        noise=noise,
        dropped={"sensors_never_sighted": int(n - len(kept))},
        source=f"simulate_robot(n_sensors={n}, n_steps={T}, kind={kind!r}, area={area}, seed={seed})",
    )
    world = RobotWorld(
        positions=pos,
        orientations=phi,
        edges=edges,
        visited=np.array(visited),
        start=np.array([start_xy[0], start_xy[1], 0.0]),
        range_redraws=redraws,
    )
    return log, world


def simulate_robot(*args, **kwargs) -> RobotLog:
    """A simulated :class:`~sensorcal_jax.io.robot.RobotLog` (thesis §5.1; see the module docstring): the log
    of :func:`simulate_robot_with_world`, which takes the same arguments."""
    return simulate_robot_with_world(*args, **kwargs)[0]


# help() and inspect.signature show the parameters the call takes, not (*args, **kwargs)
simulate_robot.__signature__ = inspect.signature(simulate_robot_with_world).replace(return_annotation=RobotLog)
