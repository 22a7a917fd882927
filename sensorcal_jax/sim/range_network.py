"""Range-network simulator of thesis Ch.6 §3, for networks of any size.

A W x W area (100 x 100 in the thesis); ``n_beacons`` beacons; the sensors uniform over the area; every node
measures every other node within ``sensing_range`` (None = unlimited); readings r_ij ~ N(d_ij, d_ij)
(sd = sqrt(true distance)) with negative draws truncated to 0.  By default each node takes its own readings
(directional data: r_ij and r_ji independent), as in the thesis.  Seeded and deterministic.

Anchor layouts (``anchor_layout``): ``"centre"`` (the thesis: near the centre, one per quadrant, offsets
U(beacon_spread) per axis in units of area/100), ``"grid"`` (on a regular grid over the area: ceil(sqrt(B))
columns, ceil(B / columns) rows, cell centres, filled row by row from y = 0), ``"random"`` (uniform over the
area).  The beacon count is ``n_beacons``, or ``anchor_fraction`` x ``n_sensors`` (rounded, at least 3) when
that is given.  The beacons are nodes 0..B-1, the sensors follow.

Output form (``format``): ``"dense"`` (the N x N ``ranges`` matrix), ``"sparse"`` (``pairs``, ``readings``,
``n_nodes``: the pairs within ``sensing_range`` found by a k-d tree, noise drawn per reading, so nothing N x N
is built), or ``"auto"`` (the default: sparse above ``SPARSE_ABOVE`` nodes when ``sensing_range`` is finite,
else dense).  The dense path is the thesis simulator unchanged (same seed, same bytes); the sparse one places
the nodes identically (same seed, same positions, same measured pairs) but draws the readings' noise in another
order, so its readings are another realisation of the same distribution.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ..io.ranges_sparse import dense_to_coo
from ..models.range import MeasurementModel

__all__ = ["simulate_range_network", "beacon_positions", "grid_positions", "ANCHOR_LAYOUTS", "SPARSE_ABOVE"]

ANCHOR_LAYOUTS = ("centre", "grid", "random")
#: ``format="auto"`` returns the sparse form above this many nodes (with a finite sensing range)
SPARSE_ABOVE = 2000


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


def grid_positions(n: int, area: float) -> np.ndarray:
    """n points on a regular grid over [0, area]^2: ceil(sqrt(n)) columns, cell centres, row by row."""
    if n == 0:
        return np.zeros((0, 2))
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    k = np.arange(n)
    return np.stack([(k % cols + 0.5) * area / cols, (k // cols + 0.5) * area / rows], 1)


def _n_beacons(n_beacons, anchor_fraction, n_sensors):
    if anchor_fraction is None:
        return int(n_beacons)
    if isinstance(anchor_fraction, bool) or not (0.0 < float(anchor_fraction) < 1.0):
        raise ValueError(f"anchor_fraction must be a number in (0, 1), got {anchor_fraction!r}")
    return max(3, int(round(float(anchor_fraction) * n_sensors)))


def _sparse_readings(rng, model, pos, sensing_range, directional):
    pr = cKDTree(pos).query_pairs(float(sensing_range), output_type="ndarray").astype(np.int64)
    pr = pr[np.lexsort((pr[:, 1], pr[:, 0]))]
    if directional:
        pr = np.concatenate([pr, pr[:, ::-1]])
        pr = pr[np.lexsort((pr[:, 1], pr[:, 0]))]
    d = np.linalg.norm(pos[pr[:, 0]] - pos[pr[:, 1]], axis=1)
    return pr, model.sample(rng, d)


def simulate_range_network(
    seed: int = 0,
    n_sensors: int = 40,
    n_beacons: int = 4,
    area: float = 100.0,
    sensing_range: float | None = None,
    directional: bool = True,
    measurement: MeasurementModel | None = None,
    beacon_spread=(5.0, 25.0),
    anchor_layout: str = "centre",
    anchor_fraction: float | None = None,
    format: str = "auto",
) -> dict:
    """Return a data dict in the ``.npz`` file format (see ``sensorcal_jax.io.ranges``), dense or sparse.

    Keys: ranges (N x N, NaN = none) or pairs / readings / n_nodes, anchors (beacon indices 0..B-1),
    anchor_positions (B x 2), positions (N x 2 truth), max_range, directional, area.
    N = B + n_sensors; the beacons come first.
    """
    if anchor_layout not in ANCHOR_LAYOUTS:
        raise ValueError(f"anchor_layout must be one of {ANCHOR_LAYOUTS}, got {anchor_layout!r}")
    if format not in ("dense", "sparse", "auto"):
        raise ValueError(f"format must be 'dense', 'sparse' or 'auto', got {format!r}")
    n_beacons = _n_beacons(n_beacons, anchor_fraction, n_sensors)
    if n_sensors < 1 or n_beacons < 0:
        raise ValueError(f"need n_sensors >= 1 and n_beacons >= 0, got {n_sensors}, {n_beacons}")
    if sensing_range is not None and not sensing_range > 0:
        raise ValueError(f"sensing_range must be positive or None, got {sensing_range}")
    n = n_beacons + n_sensors
    sparse = format == "sparse" or (format == "auto" and sensing_range is not None and n > SPARSE_ABOVE)
    model = measurement or MeasurementModel("gaussian_sqrt")
    rng = np.random.default_rng(seed)
    if anchor_layout == "centre":
        beacons = beacon_positions(rng, n_beacons, area, beacon_spread)
    elif anchor_layout == "grid":
        beacons = grid_positions(n_beacons, area)
    else:
        beacons = rng.uniform(0.0, area, size=(n_beacons, 2))
    sensors = rng.uniform(0.0, area, size=(n_sensors, 2))
    pos = np.vstack([beacons.reshape(-1, 2), sensors])
    anchors = np.arange(n_beacons)  # beacons know each other's positions; their mutual readings carry no information
    out = {
        "anchors": anchors,
        "anchor_positions": pos[anchors],
        "positions": pos,
        "max_range": np.inf if sensing_range is None else float(sensing_range),
        "directional": bool(directional),
        "area": np.array([[0.0, 0.0], [area, area]]),
    }
    if sparse and sensing_range is not None:
        pairs, readings = _sparse_readings(rng, model, pos, sensing_range, directional)
        out.update(pairs=pairs, readings=readings, n_nodes=np.int64(n))
        return out
    if sparse and n > 4096:
        raise ValueError(
            f"sensing_range: None (every pair measured) gives N^2 = {n * n} readings; the sparse "
            "form needs a finite sensing_range at this size"
        )
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    r = model.sample(rng, d)
    if not directional:
        r = np.triu(r, 1)
        r = r + r.T
    if sensing_range is not None:
        r = np.where(d <= sensing_range, r, np.nan)
    np.fill_diagonal(r, np.nan)
    if sparse:  # every pair measured, small N: the dense draws in the sparse form
        pairs, readings = dense_to_coo(r, directional)
        out.update(pairs=pairs, readings=readings, n_nodes=np.int64(n))
    else:
        out["ranges"] = r
    return out
