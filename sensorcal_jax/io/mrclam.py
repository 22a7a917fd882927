"""The UTIAS MRCLAM data set (Leung et al., IJRR 2011) as a range-bearing :class:`RobotLog`.

Files of a data set folder (whitespace separated, ``#`` comment lines): ``Barcodes.dat`` (subject,
barcode), ``Landmark_Groundtruth.dat`` (subject, x, y, sd x, sd y), ``RobotK_Odometry.dat`` (time,
forward velocity, angular velocity: velocity *commands*, ~67 Hz) and ``RobotK_Measurement.dat``
(time, barcode, range, bearing).  Subjects 1-5 are the robots, those with a ground-truth row the
landmarks (the sensors of Ch.7).

What :func:`load_mrclam` does:

* Sightings are mapped barcode -> subject.  Dropped, each counted in ``dropped``: sightings of the
  robots' barcodes (``"other_robot"``), of a barcode not in ``Barcodes.dat`` or of a subject that is
  neither a robot nor has ground truth (``"unknown_barcode"``), before the first odometry command
  (``"before_first_odometry"``) or after the last one (``"after_last_odometry"``: the last command's
  duration is unknown), outside ``time_window`` (``"outside_time_window"``), beyond ``max_sightings``
  (``"beyond_max_sightings"``).  The counts are of the robot's whole measurement file.
* Poses are the distinct times of the kept sightings; sightings at one time share a pose; pose 0 is
  the first sighting's time.
* Between consecutive pose times the velocity commands are integrated exactly: command ``i`` holds
  from its time until the next command's, the unicycle moves on the arc it defines (chord
  ``v dt sinc(w dt / 2)`` along the mid-arc heading, exact also as ``w -> 0``).  The relative motion
  ``(dx, dy, dtheta)`` in the previous pose's frame becomes ``rotation = atan2(dy, dx)`` (0 when the
  translation is below 1e-9 m), ``translation = hypot(dx, dy)``, ``rotation2 = wrap(dtheta -
  rotation)``: odometry (T, 3).
* Sensor ids are the landmark subject ids as strings (``"6"`` .. ``"20"``), numbered in order of
  first sighting (as the folder format and the simulator number them).
* ``truth_sensors`` is ``Landmark_Groundtruth.dat`` with the rows of subjects 11 and 17 exchanged
  (:data:`SWAPPED`; ``swap=None`` turns it off): in Dataset 1 the two are swapped relative to their
  barcodes (the data README: distances between landmarks sighted at one instant agree with the
  ground truth only after the exchange; the dead-reckoning check in ``tests/test_robot_io.py`` sees
  the same: robot 1's first 300 sightings align to 0.43 m RMSE swapped, 2.6 m not).  The frame is
  the Vicon frame (``truth_frame="other"``): score after a rigid alignment.
* Dead reckoning from the commands drifts (robot 1, first 300 sightings, 9.2 m of path: the
  per-landmark means of the sightings placed by the integrated odometry align to the ground truth to
  0.43 m RMSE, 1.2 m for the landmark seen last); the estimators are what remove it.
* ``noise`` defaults to :data:`MRCLAM_NOISE`, the data README's GTSAM set-up: odometry sd 5 % of the
  motion + 1 cm, bearing sd 0.05 rad, range sd 0.10 m.  It is a documented choice, not a fit.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from ..models.robot import NoiseModel
from .robot import RobotLog

__all__ = ["load_mrclam", "integrate_unicycle", "MRCLAM_NOISE", "SWAPPED", "ROBOT_SUBJECTS"]

SWAPPED = (11, 17)
ROBOT_SUBJECTS = (1, 2, 3, 4, 5)
MRCLAM_NOISE = NoiseModel(
    rot_frac=0.05, trans_frac=0.05, rot_floor=0.01, trans_floor=0.01, meas_pos_sd=0.10, meas_ang_sd=0.05
)
_MIN_TRANS = 1e-9


def _read(path: Path, fields: tuple) -> tuple[np.ndarray, np.ndarray]:
    """(rows as floats, their line numbers) of a whitespace file; ``fields`` = ((name, is_int), ...).

    Fast path ``np.loadtxt``; any doubt (a parse error, a wrong width, a non-finite number, a non-integer
    in an integer field) re-reads line by line, which raises naming the line and the field."""
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    try:
        with open(path) as f:
            lines = np.array([i for i, line in enumerate(f, 1) if line.split("#", 1)[0].strip()])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # an empty file: the slow path says so
            data = np.loadtxt(path, comments="#", ndmin=2, dtype=float)
        ints = [k for k, (_, is_int) in enumerate(fields) if is_int]
        if (
            len(lines)
            and data.shape == (len(lines), len(fields))
            and np.isfinite(data).all()
            and np.all(data[:, ints] == np.round(data[:, ints]))
        ):
            return data, lines
    except ValueError:
        pass
    return _read_slow(path, fields)


def _read_slow(path: Path, fields: tuple) -> tuple[np.ndarray, np.ndarray]:
    rows = []
    with open(path, errors="replace") as f:  # undecodable bytes fail as a field, with the line
        for line_no, line in enumerate(f, 1):
            text = line.split("#", 1)[0].split()
            if not text:
                continue
            if len(text) != len(fields):
                raise ValueError(
                    f"{path}: line {line_no}: {len(text)} fields, expected {len(fields)} "
                    f"({', '.join(n for n, _ in fields)})"
                )
            row = []
            for (name, is_int), t in zip(fields, text):
                try:
                    v = float(t)  # an integer field may be written as a float (Plaza: 2.0e+000), as loadtxt reads it
                except ValueError:
                    v = None
                if v is None or (is_int and np.isfinite(v) and v != round(v)):
                    what = "an integer" if is_int else "a number"
                    raise ValueError(f"{path}: line {line_no}: field {name!r}: not {what}: {t!r}")
                if not np.isfinite(v):
                    raise ValueError(f"{path}: line {line_no}: field {name!r}: not finite: {t!r}")
                row.append(v)
            rows.append((line_no, row))
    if not rows:
        raise ValueError(f"{path}: no data lines")
    return np.array([r for _, r in rows], float), np.array([i for i, _ in rows])


def _wrap(a):
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def integrate_unicycle(cmd_t, v, w, times) -> np.ndarray:
    """World poses (len(times), 3) at ``times`` (sorted, within ``[cmd_t[0], cmd_t[-1]]``) from pose (0, 0, 0)
    at ``times[0]``: command ``i`` (``v[i]`` m/s, ``w[i]`` rad/s) holds on ``[cmd_t[i], cmd_t[i + 1])``; each
    constant piece is an exact arc.  Headings are not wrapped."""
    cmd_t, v, w, times = (np.asarray(a, float) for a in (cmd_t, v, w, times))
    inner = cmd_t[(cmd_t > times[0]) & (cmd_t < times[-1])]
    knots = np.union1d(times, inner)  # sorted breakpoints: every pose time and every command change in between
    active = np.searchsorted(cmd_t, knots[:-1], side="right") - 1
    dt = np.diff(knots)
    dth = w[active] * dt
    chord = v[active] * dt * np.sinc(dth / (2 * np.pi))  # np.sinc(x) = sin(pi x) / (pi x): sin(dth/2) / (dth/2)
    th0 = np.concatenate([[0.0], np.cumsum(dth)])
    mid = th0[:-1] + 0.5 * dth
    x = np.concatenate([[0.0], np.cumsum(chord * np.cos(mid))])
    y = np.concatenate([[0.0], np.cumsum(chord * np.sin(mid))])
    at = np.searchsorted(knots, times)
    return np.stack([x[at], y[at], th0[at]], 1)


def _relative_odometry(poses) -> np.ndarray:
    """(T + 1, 3) world poses -> (T, 3) (rotation, translation, rotation2)."""
    d = poses[1:, :2] - poses[:-1, :2]
    c, s = np.cos(poses[:-1, 2]), np.sin(poses[:-1, 2])
    dx, dy = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    trans = np.hypot(dx, dy)
    rot = np.where(trans < _MIN_TRANS, 0.0, np.arctan2(dy, dx))
    return np.stack([rot, trans, _wrap(np.diff(poses[:, 2]) - rot)], 1)


def _check_arguments(path, robot, max_sightings, time_window, swap, noise):
    """``load_mrclam``'s arguments checked: (folder, robot, (t0, t1) or None, swap pair or None, noise)."""
    folder = Path(os.fspath(path))
    if not folder.is_dir():
        raise ValueError(f"{folder}: MRCLAM data set folder not found")
    if isinstance(robot, bool) or not isinstance(robot, (int, np.integer)) or int(robot) not in ROBOT_SUBJECTS:
        raise ValueError(f"robot must be one of {ROBOT_SUBJECTS}, got {robot!r}")
    is_int = isinstance(max_sightings, (int, np.integer)) and not isinstance(max_sightings, bool)
    if max_sightings is not None and not (is_int and max_sightings >= 1):
        raise ValueError(f"max_sightings must be a positive integer or None, got {max_sightings!r}")
    window = None
    if time_window is not None:
        try:
            t0, t1 = (float(a) for a in time_window)
        except (TypeError, ValueError):
            raise ValueError(f"time_window must be (t0, t1) in seconds, got {time_window!r}") from None
        if not (np.isfinite(t0) and np.isfinite(t1) and t0 < t1):
            raise ValueError(f"time_window must be finite with t0 < t1, got {time_window!r}")
        window = (t0, t1)
    if swap is not None:
        try:
            pair = tuple(int(c) for c in swap)
        except (TypeError, ValueError):
            pair = ()
        if len(pair) != 2 or pair[0] == pair[1]:
            raise ValueError(f"swap must be two distinct subject ids or None, got {swap!r}")
        swap = pair
    noise = MRCLAM_NOISE if noise is None else noise
    if not isinstance(noise, NoiseModel):
        raise ValueError(f"noise must be a NoiseModel or None, got {type(noise).__name__}")
    return folder, int(robot), window, swap, noise


def _barcode_subjects(bc, bc_lines, bc_path) -> dict:
    """Barcode -> subject id, from Barcodes.dat's rows (a barcode listed twice is an error)."""
    barcode_to_subject, first_line = {}, {}
    for (subj, code), line in zip(bc.astype(int), bc_lines):
        if code in barcode_to_subject:
            raise ValueError(
                f"{bc_path}: line {line}: field 'barcode': {code} repeated (first on line {first_line[code]})"
            )
        barcode_to_subject[int(code)], first_line[code] = int(subj), line
    return barcode_to_subject


def _landmark_truth(gt, gt_lines, gt_path, swap) -> dict:
    """Subject id -> true (x, y), from Landmark_Groundtruth.dat's rows, the ``swap`` pair exchanged."""
    truth, first_line = {}, {}
    for row, line in zip(gt, gt_lines):
        s = int(row[0])
        if s in truth:
            raise ValueError(f"{gt_path}: line {line}: field 'subject': {s} repeated (first on line {first_line[s]})")
        truth[s], first_line[s] = row[1:3].copy(), line
    if swap is not None:
        a, b = swap
        for c in (a, b):
            if c not in truth:
                raise ValueError(f"{gt_path}: no row for subject {c} of swap={swap}")
        truth[a], truth[b] = truth[b], truth[a]
    return truth


def _check_increasing(t, lines, path) -> None:
    """A file's times never go back (the line that does is named)."""
    bad = np.flatnonzero(np.diff(t) < 0)
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"{path}: line {lines[k + 1]}: field 'time': {t[k + 1]} is earlier than line {lines[k]}'s "
            f"{t[k]} (the time goes back here; rows must be in time order)"
        )


def _kept_sightings(t_meas, subj, truth, odo, window, max_sightings):
    """The measurement rows kept (landmark sightings within the odometry's span, the time window and the
    first ``max_sightings``) and the count of each drop."""
    is_robot = np.isin(subj, ROBOT_SUBJECTS)
    is_landmark = np.array([s in truth and not r for s, r in zip(subj, is_robot)])
    dropped = {"other_robot": int(is_robot.sum()), "unknown_barcode": int((~is_robot & ~is_landmark).sum())}
    keep = is_landmark.copy()
    early, late = t_meas < odo[0, 0], t_meas > odo[-1, 0]
    dropped["before_first_odometry"] = int((keep & early).sum())
    dropped["after_last_odometry"] = int((keep & late).sum())
    keep &= ~early & ~late
    if window is not None:
        t0, t1 = window
        rel = t_meas - odo[0, 0]
        outside = keep & ((rel < t0) | (rel > t1))
        dropped["outside_time_window"] = int(outside.sum())
        keep &= ~outside
    rows = np.flatnonzero(keep)
    if max_sightings is not None:
        dropped["beyond_max_sightings"] = int(max(0, len(rows) - max_sightings))
        rows = rows[:max_sightings]
    return rows, dropped


def load_mrclam(
    path,
    robot: int = 1,
    max_sightings: int | None = None,
    time_window=None,
    noise: NoiseModel | None = None,
    *,
    swap: tuple | None = SWAPPED,
) -> RobotLog:
    """One robot of an MRCLAM data set folder (see the module docstring).

    max_sightings: keep the first K landmark sightings (after the other drops).  time_window: ``(t0, t1)``
    seconds relative to the robot's first odometry command; only sightings with ``t0 <= t - t_first <= t1``.
    swap: the two subjects whose ground-truth rows are exchanged (Dataset 1's error); ``None`` for a
    data set without it (the other MRCLAM data sets are not known to have it).
    """
    folder, robot, window, swap, noise = _check_arguments(path, robot, max_sightings, time_window, swap, noise)
    bc_path = folder / "Barcodes.dat"
    bc, bc_lines = _read(bc_path, (("subject", True), ("barcode", True)))
    gt_path = folder / "Landmark_Groundtruth.dat"
    gt, gt_lines = _read(gt_path, (("subject", True), ("x", False), ("y", False), ("x_sd", False), ("y_sd", False)))
    odo_path = folder / f"Robot{robot}_Odometry.dat"
    odo, odo_lines = _read(odo_path, (("time", False), ("forward_velocity", False), ("angular_velocity", False)))
    meas_path = folder / f"Robot{robot}_Measurement.dat"
    meas, meas_lines = _read(meas_path, (("time", False), ("barcode", True), ("range", False), ("bearing", False)))
    barcode_to_subject = _barcode_subjects(bc, bc_lines, bc_path)
    truth = _landmark_truth(gt, gt_lines, gt_path, swap)
    _check_increasing(odo[:, 0], odo_lines, odo_path)
    t_meas, subj = meas[:, 0], np.array([barcode_to_subject.get(int(c), -1) for c in meas[:, 1]])
    _check_increasing(t_meas, meas_lines, meas_path)
    bad = np.flatnonzero(meas[:, 2] <= 0)
    if bad.size:
        raise ValueError(f"{meas_path}: line {meas_lines[bad[0]]}: field 'range': must be > 0, got {meas[bad[0], 2]}")
    rows, dropped = _kept_sightings(t_meas, subj, truth, odo, window, max_sightings)
    if len(rows) == 0:
        raise ValueError(f"{meas_path}: no landmark sightings left after the drops {dropped}")

    times, step = np.unique(t_meas[rows], return_inverse=True)
    if len(times) < 2:
        raise ValueError(f"{meas_path}: the kept sightings are all at one time ({times[0]}): no motion to log")
    ref = odo[0, 0]  # integrate in seconds since the first command (float64 keeps sub-microsecond resolution)
    poses = integrate_unicycle(odo[:, 0] - ref, odo[:, 1], odo[:, 2], times - ref)
    ids = list(dict.fromkeys(int(s) for s in subj[rows]))  # landmarks in order of first sighting
    index = {s: i for i, s in enumerate(ids)}
    return RobotLog(
        odometry=_relative_odometry(poses),
        step=step.astype(np.int64),
        sensor=np.array([index[int(s)] for s in subj[rows]], dtype=np.int64),
        z=meas[rows][:, 2:4].copy(),
        kind="range_bearing",
        sensor_ids=tuple(str(s) for s in ids),
        truth_sensors=np.array([truth[s] for s in ids]),
        truth_frame="other",
        noise=noise,
        dropped=dropped,
        source=f"{folder} robot {robot}",
    )
