"""A robot's log (Ch.7): odometry steps and sightings of uniquely identified sensors, validated at the boundary.

``RobotLog`` is what the simulator and every loader produce and what every sampler and
filter consumes; the conventions (pose 0 at the origin, odometry row ``t - 1`` the motion
from pose ``t - 1`` to pose ``t``, sighting kinds) are those of
:mod:`sensorcal_jax.models.robot`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..models.robot import KINDS, NoiseModel

__all__ = ["RobotLog", "validate_log"]


@dataclass(frozen=True)
class RobotLog:
    """odometry (T, 2 | 3): rotation, translation[, rotation2] per step (rad, m);
    step (K,) pose index in [0, T] of each sighting, non-decreasing; sensor (K,) index into
    ``sensor_ids``; z (K, 1) range, (K, 2) range, bearing or (K, 3) dx, dy, dtheta (``kind``).

    truth_sensors (n, 2): true sensor positions, in the start-pose frame when ``truth_frame ==
    "start"`` (the simulator) or in another frame (``"other"``, e.g. MRCLAM's Vicon frame: scored
    after a rigid alignment).  truth_poses (T + 1, 3): the true path in the start frame, if known.
    noise: the data's noise model (the simulator's, or the loader's documented one); dropped: rows
    a loader left out, by reason (every drop is counted here).  pose_times (T + 1,): the time (s) of
    each pose, where the log has times (e.g. Plaza), for plotting against time; finite and
    non-decreasing.  notes: counted facts about the data that are not drops (e.g.
    ``{"sensors_sighted_once": [...]}``: kept, but a sensor seen once constrains only a ring or a
    point of its position); ``first()`` keeps both (``pose_times`` cut to the poses kept)."""

    odometry: np.ndarray
    step: np.ndarray
    sensor: np.ndarray
    z: np.ndarray
    kind: str
    sensor_ids: tuple
    truth_sensors: np.ndarray | None = None
    truth_frame: str = "start"
    truth_poses: np.ndarray | None = None
    noise: NoiseModel | None = None
    dropped: dict = field(default_factory=dict)
    source: str = ""
    pose_times: np.ndarray | None = None
    notes: dict = field(default_factory=dict)

    def __post_init__(self):
        validate_log(self)

    @property
    def n_steps(self) -> int:
        return int(self.odometry.shape[0])

    @property
    def n_sensors(self) -> int:
        return len(self.sensor_ids)

    @property
    def n_sightings(self) -> int:
        return int(self.step.shape[0])

    def first(self, n_sightings: int) -> RobotLog:
        """The log up to its first ``n_sightings`` sightings (odometry cut at the last pose used;
        sensors never seen in that prefix are dropped and counted)."""
        if not isinstance(n_sightings, (int, np.integer)) or n_sightings < 1:
            raise ValueError(f"n_sightings must be a positive integer, got {n_sightings!r}")
        k = min(int(n_sightings), self.n_sightings)
        last = int(self.step[k - 1])
        return self._subset(np.arange(k), last)

    def _subset(self, rows, last_step) -> RobotLog:
        seen = np.unique(self.sensor[rows])
        remap = -np.ones(self.n_sensors, int)
        remap[seen] = np.arange(len(seen))
        dropped = dict(self.dropped)
        if len(seen) < self.n_sensors:
            dropped["sensors_not_seen_in_prefix"] = (
                dropped.get("sensors_not_seen_in_prefix", 0) + self.n_sensors - len(seen)
            )
        truth = None if self.truth_sensors is None else self.truth_sensors[seen]
        poses = None if self.truth_poses is None else self.truth_poses[: last_step + 1]
        times = None if self.pose_times is None else self.pose_times[: last_step + 1]
        return replace(
            self,
            odometry=self.odometry[:last_step],
            step=self.step[rows],
            sensor=remap[self.sensor[rows]],
            z=self.z[rows],
            sensor_ids=tuple(self.sensor_ids[i] for i in seen),
            truth_sensors=truth,
            truth_poses=poses,
            pose_times=times,
            dropped=dropped,
        )


def _finite(name, a):
    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.argwhere(bad)[0]
        raise ValueError(f"{name}: non-finite value {a[tuple(idx)]!r} at row {idx[0]}")


def validate_log(log: RobotLog) -> None:
    """Shapes, types, ranges and finiteness of every field; raises ValueError naming the field."""
    u = np.asarray(log.odometry)
    if u.ndim != 2 or u.shape[1] not in (2, 3):
        raise ValueError(f"odometry must have shape (T, 2) or (T, 3), got {u.shape}")
    if u.shape[0] < 1:
        raise ValueError("odometry is empty: the log needs at least one motion step")
    _finite("odometry", u.astype(float))
    if log.kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {log.kind!r}")
    step, sensor, z = np.asarray(log.step), np.asarray(log.sensor), np.asarray(log.z)
    if step.ndim != 1 or sensor.shape != step.shape:
        raise ValueError(f"step and sensor must be 1-D of one length, got {step.shape} and {sensor.shape}")
    if step.shape[0] == 0:
        raise ValueError("the log has no sightings: the robot saw no sensor")
    if not np.issubdtype(step.dtype, np.integer) or not np.issubdtype(sensor.dtype, np.integer):
        raise ValueError(f"step and sensor must be integer arrays, got {step.dtype} and {sensor.dtype}")
    width = {"range": 1, "range_bearing": 2, "relative_pose": 3}[log.kind]
    if z.shape != (step.shape[0], width):
        raise ValueError(f"z must have shape ({step.shape[0]}, {width}) for kind {log.kind!r}, got {z.shape}")
    _finite("z", z.astype(float))
    if step.min() < 0 or step.max() > u.shape[0]:
        raise ValueError(f"step must lie in [0, {u.shape[0]}] (pose indices), got [{step.min()}, {step.max()}]")
    if np.any(np.diff(step) < 0):
        k = int(np.flatnonzero(np.diff(step) < 0)[0]) + 1
        raise ValueError(f"step must be non-decreasing: sighting {k} has step {step[k]} after {step[k - 1]}")
    ids = tuple(log.sensor_ids)
    if len(set(ids)) != len(ids):
        raise ValueError("sensor_ids must be unique")
    if sensor.min() < 0 or sensor.max() >= len(ids):
        raise ValueError(f"sensor indices must lie in [0, {len(ids)}), got [{sensor.min()}, {sensor.max()}]")
    unseen = sorted(set(range(len(ids))) - set(np.unique(sensor).tolist()))
    if unseen:
        raise ValueError(f"sensors never sighted (drop them or add sightings): {[ids[i] for i in unseen]}")
    if log.kind in ("range", "range_bearing") and np.any(z[:, 0] <= 0):
        k = int(np.flatnonzero(z[:, 0] <= 0)[0])
        raise ValueError(f"z: range must be > 0, got {z[k, 0]} at sighting {k}")
    if log.truth_sensors is not None:
        t = np.asarray(log.truth_sensors)
        if t.ndim != 2 or t.shape[0] != len(ids) or t.shape[1] not in (2, 3):
            raise ValueError(f"truth_sensors must have shape ({len(ids)}, 2 | 3), got {t.shape}")
        _finite("truth_sensors", t.astype(float))
    if log.truth_frame not in ("start", "other"):
        raise ValueError(f"truth_frame must be 'start' or 'other', got {log.truth_frame!r}")
    if log.truth_poses is not None:
        p = np.asarray(log.truth_poses)
        if p.shape != (u.shape[0] + 1, 3):
            raise ValueError(f"truth_poses must have shape ({u.shape[0] + 1}, 3), got {p.shape}")
        _finite("truth_poses", p.astype(float))
    if log.pose_times is not None:
        pt = np.asarray(log.pose_times)
        if pt.shape != (u.shape[0] + 1,):
            raise ValueError(f"pose_times must have shape ({u.shape[0] + 1},), got {pt.shape}")
        _finite("pose_times", pt.astype(float))
        if np.any(np.diff(pt) < 0):
            k = int(np.flatnonzero(np.diff(pt) < 0)[0]) + 1
            raise ValueError(f"pose_times must be non-decreasing: pose {k} at {pt[k]} after {pt[k - 1]}")
    if not isinstance(log.notes, dict):
        raise ValueError(f"notes must be a dict, got {type(log.notes).__name__}")
    if log.noise is not None and not isinstance(log.noise, NoiseModel):
        raise ValueError(f"noise must be a NoiseModel or None, got {type(log.noise).__name__}")
