"""Range-network simulator of thesis Ch.6 §3.

A W x W area (100 x 100 in the thesis); ``n_beacons`` beacons near the centre,
one per quadrant (for 4 beacons); the sensors uniform over the area; every
node measures every other node within ``sensing_range`` (None = unlimited);
readings r_ij ~ N(d_ij, d_ij) (sd = sqrt(true distance)) with negative draws
truncated to 0.  By default each node takes its own readings (directional
data: r_ij and r_ji independent), as in the thesis.  Seeded and deterministic.
"""
from __future__ import annotations

import numpy as np

from ..models.range import MeasurementModel

__all__ = ["simulate_range_network", "beacon_positions"]


def beacon_positions(rng, n_beacons: int, area: float, spread=(5.0, 25.0)) -> np.ndarray:
    """Beacons near the centre: beacon q in quadrant q mod 4 at a U(spread) offset per axis."""
    c = area / 2.0
    signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], float)
    lo, hi = spread
    out = []
    for q in range(n_beacons):
        off = rng.uniform(lo, hi, size=2) * area / 100.0
        out.append(c + signs[q % 4] * off)
    return np.array(out)


def simulate_range_network(
    seed: int = 0,
    n_sensors: int = 40,
    n_beacons: int = 4,
    area: float = 100.0,
    sensing_range: float | None = None,
    directional: bool = True,
    measurement: MeasurementModel | None = None,
    beacon_spread=(5.0, 25.0),
) -> dict:
    """Return a data dict in the ``.npz`` file format (see ``sensorcal_jax.io.ranges``).

    Keys: ranges (N x N, NaN = none), anchors (beacon indices 0..B-1),
    anchor_positions (B x 2), positions (N x 2 truth), max_range, directional, area.
    N = n_beacons + n_sensors; the beacons come first.
    """
    if n_sensors < 1 or n_beacons < 0:
        raise ValueError(f"need n_sensors >= 1 and n_beacons >= 0, got {n_sensors}, {n_beacons}")
    if sensing_range is not None and not sensing_range > 0:
        raise ValueError(f"sensing_range must be positive or None, got {sensing_range}")
    model = measurement or MeasurementModel("gaussian_sqrt")
    rng = np.random.default_rng(seed)
    beacons = beacon_positions(rng, n_beacons, area, beacon_spread)
    sensors = rng.uniform(0.0, area, size=(n_sensors, 2))
    pos = np.vstack([beacons.reshape(-1, 2), sensors])
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    r = model.sample(rng, d)
    if not directional:
        r = np.triu(r, 1)
        r = r + r.T
    if sensing_range is not None:
        r = np.where(d <= sensing_range, r, np.nan)
    np.fill_diagonal(r, np.nan)
    # beacons know each other's positions; their mutual readings carry no information
    anchors = np.arange(n_beacons)
    return {
        "ranges": r,
        "anchors": anchors,
        "anchor_positions": pos[anchors],
        "positions": pos,
        "max_range": np.inf if sensing_range is None else float(sensing_range),
        "directional": bool(directional),
        "area": np.array([[0.0, 0.0], [area, area]]),
    }
