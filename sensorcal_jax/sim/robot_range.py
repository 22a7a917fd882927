"""A simulated range-only robot log (kind ``range``): a robot driving a loop past radio beacons.

The robot drives ``n_rows`` odometry rows (rotation, translation, rotation2 = 0) along a rounded path of
``laps`` laps around the origin; each row it ranges to every beacon within ``max_range`` with probability
``rate``: ``r = (1 + kappa) |m - s| + offset_j + e``, ``e ~ N(0, sigma^2)``.  The odometry is the true motion
plus the noise of ``NoiseModel`` (drawn with the true motion's sd) and a constant heading bias per row.
Everything is in the start frame (pose 0 = (0, 0, 0)); the truth is kept for scoring.
"""

from __future__ import annotations

import numpy as np

from ..io.robot import RobotLog
from ..models.robot import NoiseModel

__all__ = ["simulate_range_robot"]


def simulate_range_robot(
    n_rows: int = 120,
    beacons=((6.0, 4.0), (-3.0, 8.0), (2.0, -6.0)),
    radius: float = 6.0,
    laps: float = 1.0,
    offsets=None,
    kappa: float = 0.0,
    sigma: float = 0.1,
    bias: float = 0.0,
    rate: float = 0.5,
    max_range: float = 100.0,
    noise: NoiseModel | None = None,
    seed: int = 0,
) -> RobotLog:
    rng = np.random.default_rng(seed)
    noise = noise or NoiseModel.table7_1("low")
    B = np.asarray(beacons, float)
    n = len(B)
    offsets = np.zeros(n) if offsets is None else np.asarray(offsets, float)
    turn = 2 * np.pi * laps / n_rows
    trans = radius * turn
    true_u = np.c_[np.full(n_rows, turn / 2), np.full(n_rows, trans), np.full(n_rows, turn / 2)]
    poses = np.zeros((n_rows + 1, 3))
    for t, (r1, tr, r2) in enumerate(true_u):
        x, y, h = poses[t]
        h1 = h + r1
        poses[t + 1] = (x + tr * np.cos(h1), y + tr * np.sin(h1), h1 + r2)
    sd = noise.odometry_sd(true_u)
    u = true_u + sd * rng.standard_normal(true_u.shape)
    u[:, 2] -= bias  # the measured rotation misses the bias the model adds back
    step, sensor, z = [], [], []
    for t in range(1, n_rows + 1):
        for j in range(n):
            d = np.linalg.norm(B[j] - poses[t, :2])
            if d <= max_range and rng.random() < rate:
                step.append(t)
                sensor.append(j)
                z.append((1 + kappa) * d + offsets[j] + sigma * rng.standard_normal())
    seen = sorted(set(sensor))
    remap = {j: i for i, j in enumerate(seen)}
    poses[:, 2] = (poses[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return RobotLog(
        odometry=u,
        step=np.asarray(step, int),
        sensor=np.asarray([remap[j] for j in sensor], int),
        z=np.asarray(z, float)[:, None],
        kind="range",
        sensor_ids=tuple(f"b{j}" for j in seen),
        truth_sensors=B[seen],
        truth_poses=poses,
        noise=noise,
        source="sim.robot_range",
    )
