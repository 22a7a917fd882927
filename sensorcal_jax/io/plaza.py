"""The Plaza range-only robot logs (CMU: Djugash, Singh, Kantor, Zhang, ICRA 2006) as a ``range`` :class:`RobotLog`.

A vehicle drives in a plaza while a radio on it ranges to stationary radio beacons (the sensors of
Ch.7, here sighted by range only).  The copies read here are GTSAM's (its Data folder).  Files of a
log ``NAME`` (e.g. ``Plaza2``) in one folder, white-space separated numbers, ``#`` comments:

=================  ========================================================================
``NAME_DR.txt``    time (s), distance since the previous row (m), heading change (rad): the
                   dead-reckoned odometry (~10 Hz), one row per motion step
``NAME_TD.txt``    time (s), radio id on the vehicle, beacon id, range (m)
``NAME_.mat``      optional, for scoring only (MATLAB): ``GT`` (time, x, y, heading: the GPS
                   path, one row per pose) and ``TL`` (beacon id, x, y: the surveyed beacons)
=================  ========================================================================

What :func:`load_plaza` does:

* Odometry: DR row ``i`` (0-based) is the motion from pose ``i`` to pose ``i + 1``, as
  ``(rotation, translation, rotation2) = (0, distance, heading change)``: GTSAM's Plaza example
  reads a row as ``Pose2(distance, 0, heading change)``, a translation along the current heading,
  then the turn.  T = the DR file's rows (Plaza2: 4,090).
* ``pose_times``: pose ``i + 1`` is at DR row ``i``'s time; pose 0 at DR row 0's time minus the
  spacing of rows 0 and 1 (a one-row log: row 0's time).  Plaza2: pose 0 at 3151.99973 s, GT's first
  row at 3152.0 s (0.27 ms apart; GT's other rows are at the DR times exactly).
* Ranges: a range at time ``t`` belongs to pose ``i + 1``, ``i`` the first DR row whose time is
  ``>= t`` (GTSAM's example attaches it after that odometry row).  Dropped, counted in ``dropped``:
  ranges before pose 0's time (``"before_first_pose"``) and after the last DR row
  (``"after_last_odometry"``); a log whose first range comes after the last DR row is an error.
* Sensor ids: the beacon ids as strings (``"0"``, ``"1"``, ...) in order of first sighting.
  ``notes``: ``sensors_sighted_once`` (kept) and ``vehicle_radios`` (the radio ids on the vehicle:
  Plaza2's is always 2; with several, their ranges are kept alike).
* Truth, when ``NAME_.mat`` exists (``truth_frame="start"``): GT's heading is offset by pi from the
  direction of motion (the data README).  Measured on Plaza2 over the 3,789 GT steps longer than
  5 cm: the direction of motion minus (GT heading + pi) has median -0.009 rad and median magnitude
  0.018 rad (90 % under 0.048 rad); the uncorrected heading is 3.12 rad off.  Pose 0 is GT row 0
  with its heading + pi; every GT pose (heading + pi) and every ``TL`` beacon is put in that pose's
  frame, so the truth path starts at (0, 0, 0) like the odometry.  ``truth_sensors`` follows
  ``sensor_ids``; a sighted beacon without a ``TL`` row is an error (naming it).
* ``noise`` is None: the caller gives the noise model.  Plaza2's ranges read 2-3 m long (the data
  README; ``tests/test_robot_io_range.py`` measures the median 2.8 m against the truth).

Bad input is a ValueError naming the file, the line and the field: a row with too few or too many
fields, a non-numeric or non-finite number, a non-integer id, times that go back (the line that
does is named), a range <= 0, a heading change beyond 2 pi (degrees?), a step longer than the
vehicle could move in its row's time (the bound: :mod:`sensorcal_jax.io.robot_checks`, 10 x the
log's 99th-percentile speed; ``max_speed`` sets it); a ``GT`` of the wrong shape or with times not
those of the poses, a ``TL`` with a repeated or missing beacon.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .mrclam import _check_increasing, _read, _wrap
from .robot import RobotLog
from .robot_checks import check_angles, check_steps, sighting_notes, step_limit

__all__ = ["load_plaza"]

_DR = (("time", False), ("distance", False), ("heading_change", False))
_TD = (("time", False), ("radio", True), ("beacon", True), ("range", False))


def _odometry(path: Path, max_speed):
    """(odometry (T, 3), pose times (T + 1,)) from the DR file, checked."""
    dr, lines = _read(path, _DR)
    _check_increasing(dr[:, 0], lines, path)
    check_angles(path, lines, "heading_change", dr[:, 2])
    t = dr[:, 0]
    times = np.concatenate([[t[0] - (t[1] - t[0]) if len(t) > 1 else t[0]], t])
    relax = "load_plaza(..., max_speed=V) or the config key data.plaza.max_speed (m/s; inf: no check)"
    dt = np.diff(times) if len(t) > 1 else None  # one row: its duration is unknown, the bound a length
    check_steps(path, lines, "distance", dr[:, 1], dt=dt, limit=max_speed, relax=relax)
    return np.stack([np.zeros(len(dr)), dr[:, 1], dr[:, 2]], 1), times


def _ranges(path: Path, times, dr_path: Path):
    """The kept ranges' (step, beacon id, range, vehicle radio) and the drops, from the TD file, checked."""
    td, lines = _read(path, _TD)
    _check_increasing(td[:, 0], lines, path)
    bad = np.flatnonzero(td[:, 3] <= 0)
    if bad.size:
        raise ValueError(f"{path}: line {lines[bad[0]]}: field 'range': must be > 0, got {td[bad[0], 3]}")
    t = td[:, 0]
    if t[0] > times[-1]:
        raise ValueError(
            f"{path}: line {lines[0]}: field 'time': the first range ({t[0]} s) comes after the last odometry "
            f"row of {dr_path} ({times[-1]} s): the two files do not overlap"
        )
    early, late = t < times[0], t > times[-1]
    keep = ~early & ~late
    if not keep.any():
        raise ValueError(f"{path}: no range within the odometry's times [{times[0]}, {times[-1]}] s of {dr_path}")
    step = np.searchsorted(times[1:], t[keep], side="left") + 1  # the first DR row at or after the range, + 1
    dropped = {"before_first_pose": int(early.sum()), "after_last_odometry": int(late.sum())}
    return step.astype(np.int64), td[keep, 2].astype(int), td[keep, 3:4].copy(), td[:, 1].astype(int), dropped


def _mat(path: Path, n_poses: int):
    """(GT, TL) of the .mat file as float arrays of the right shapes, finite."""
    import scipy.io  # deferred: SciPy's loader only for the scoring truth (.mat)
    from scipy.io.matlab import MatReadError  # deferred: with scipy.io above

    try:
        m = scipy.io.loadmat(path)
    except (OSError, ValueError, MatReadError) as e:
        raise ValueError(f"{path}: not a readable MATLAB file ({e})") from None
    missing = [k for k in ("GT", "TL") if k not in m]
    if missing:
        raise ValueError(f"{path}: no variable {missing} (GT: time, x, y, heading per pose; TL: id, x, y per beacon)")
    out = []
    for key, shape in (("GT", (n_poses, 4)), ("TL", (None, 3))):
        try:
            a = np.asarray(m[key], float)
        except (TypeError, ValueError):
            raise ValueError(f"{path}: {key} is not a numeric matrix") from None
        if a.ndim != 2 or a.shape[1] != shape[1] or (shape[0] is not None and a.shape[0] != shape[0]) or not a.size:
            want = f"({shape[0]}, 4): one row per pose (the DR file's rows + the start)" if key == "GT" else "(n, 3)"
            raise ValueError(f"{path}: {key} has shape {a.shape}, expected {want}")
        bad = np.argwhere(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"{path}: {key} row {bad[0][0] + 1}, column {bad[0][1] + 1}: not finite")
        out.append(a)
    return out


def _truth(path: Path, times, ids, td_path: Path):
    """(truth_poses (T + 1, 3), truth_sensors (n, 2)) in the start frame (the module docstring)."""
    gt, tl = _mat(path, len(times))
    tol = 0.5 * float(np.median(np.diff(times)))
    off = np.abs(gt[:, 0] - times)
    k = int(np.argmax(off))
    if off[k] > tol:
        raise ValueError(
            f"{path}: GT row {k + 1}: time {gt[k, 0]} is {off[k]:.3g} s from pose {k}'s ({times[k]} s, from the "
            f"DR file): GT must have one row per pose, in order"
        )
    row_of = {}
    for r, bid in enumerate(tl[:, 0]):
        if bid != round(bid) or int(bid) in row_of:
            why = "not an integer" if bid != round(bid) else f"repeated (first on row {row_of[int(bid)] + 1})"
            raise ValueError(f"{path}: TL row {r + 1}: beacon id {bid} {why}")
        row_of[int(bid)] = r
    missing = [b for b in ids if int(b) not in row_of]
    if missing:
        raise ValueError(f"{path}: TL has no row for beacon(s) {missing} of {td_path} (TL's ids: {sorted(row_of)})")
    x0, y0, th0 = gt[0, 1], gt[0, 2], gt[0, 3] + np.pi  # GT's heading + pi: the direction of motion
    c, s = np.cos(th0), np.sin(th0)

    def to_start(xy):
        dx, dy = xy[:, 0] - x0, xy[:, 1] - y0
        return np.stack([c * dx + s * dy, -s * dx + c * dy], 1)

    poses = np.column_stack([to_start(gt[:, 1:3]), _wrap(gt[:, 3] - gt[0, 3])])
    return poses, to_start(tl[[row_of[int(b)] for b in ids], 1:3])


def load_plaza(path, name: str = "Plaza2", *, max_speed: float | None = None) -> RobotLog:
    """The Plaza log ``name`` of folder ``path`` (the module docstring): kind ``range``, truth from
    ``{name}_.mat`` when it exists.  max_speed: the fastest plausible motion (m/s); None: derived from the
    log (:mod:`sensorcal_jax.io.robot_checks`), ``math.inf``: no check."""
    folder = Path(os.fspath(path))
    if not folder.is_dir():
        raise ValueError(f"{folder}: Plaza log folder not found")
    if not isinstance(name, str) or not name.strip() or "/" in name or os.sep in name:
        raise ValueError(f"name must be the log's file prefix (e.g. 'Plaza2'), got {name!r}")
    max_speed = step_limit(max_speed, "max_speed")
    dr_path, td_path, mat_path = (folder / f"{name}{end}" for end in ("_DR.txt", "_TD.txt", "_.mat"))
    odometry, times = _odometry(dr_path, max_speed)
    step, beacon, z, radios, dropped = _ranges(td_path, times, dr_path)
    ids = list(dict.fromkeys(int(b) for b in beacon))  # beacons in order of first sighting
    index = {b: j for j, b in enumerate(ids)}
    sensor = np.array([index[int(b)] for b in beacon], dtype=np.int64)
    sensor_ids = tuple(str(b) for b in ids)
    truth_poses = truth_sensors = None
    if mat_path.exists():
        truth_poses, truth_sensors = _truth(mat_path, times, sensor_ids, td_path)
    notes = {**sighting_notes(sensor, sensor_ids), "vehicle_radios": sorted({int(r) for r in radios})}
    return RobotLog(
        odometry=odometry,
        step=step,
        sensor=sensor,
        z=z,
        kind="range",
        sensor_ids=sensor_ids,
        truth_sensors=truth_sensors,
        truth_frame="start",
        truth_poses=truth_poses,
        noise=None,
        dropped=dropped,
        source=f"{folder / name} (Plaza)",
        pose_times=times,
        notes=notes,
    )
