"""A robot log as a folder of CSV files (the generic format; conventions of :mod:`sensorcal_jax.models.robot`).

=====================  =====================================================================
``odometry.csv``       header ``step,rotation,translation`` or
                       ``step,rotation,translation,rotation2``; one row per motion, the row with
                       ``step = t`` the motion from pose ``t - 1`` to pose ``t``; steps ``1..T``,
                       contiguous and in order (rad, m)
``sightings.csv``      header ``step,sensor,range`` (kind ``range``: range-only, e.g. UWB radios),
                       ``step,sensor,range,bearing`` (kind ``range_bearing``) or
                       ``step,sensor,dx,dy,dtheta`` (kind ``relative_pose``); ``step`` the pose
                       index in ``[0, T]``, non-decreasing; ``sensor`` any non-empty label
``truth_sensors.csv``  optional: ``sensor,x,y`` (or ``sensor,x,y,orientation``), one row per
                       sighted sensor (every one of them), in any order
``truth_poses.csv``    optional: ``step,x,y,theta``, steps ``0..T`` in order (the true path in the
                       start frame)
=====================  =====================================================================

Columns may come in any order; every field is stripped of surrounding white space; blank lines
carry nothing and are skipped.  A sensor's index is its order of first appearance in
``sightings.csv``.  Anything else (a missing or empty file, a missing, unknown or repeated column, a
row with the wrong number of fields (too few or too many), a non-numeric or non-finite number, a
non-integer step, steps out of order or not contiguous, a sighting step beyond the last pose, a
range <= 0, a bearing or ``dtheta`` beyond 2 pi in magnitude (degrees?), an odometry step longer
than plausible (the bound derived from the log, :mod:`sensorcal_jax.io.robot_checks`; ``max_step``
sets it), a truth row for an unknown or repeated sensor, sighted sensors without a truth row) is a
ValueError naming the file, the line and the field; nothing is dropped.  Sensors sighted once are
kept and listed in ``notes["sensors_sighted_once"]``.  ``save_robot_folder`` writes floats with
``repr``, so a save and a load give the same numbers bit for bit.  The noise model, ``dropped``,
``notes``, ``pose_times`` and ``source`` are not stored: the caller of ``load_robot_folder`` gives
the noise model and the truth frame.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from ..models.robot import NoiseModel
from .robot import RobotLog
from .robot_checks import check_angles, check_steps, sighting_notes, step_limit

__all__ = ["load_robot_folder", "save_robot_folder", "ODOMETRY_HEADERS", "SIGHTING_HEADERS"]

ODOMETRY_HEADERS = (("step", "rotation", "translation"), ("step", "rotation", "translation", "rotation2"))
SIGHTING_HEADERS = {
    "range": ("step", "sensor", "range"),
    "range_bearing": ("step", "sensor", "range", "bearing"),
    "relative_pose": ("step", "sensor", "dx", "dy", "dtheta"),
}
_TRUTH_HEADERS = (("sensor", "x", "y"), ("sensor", "x", "y", "orientation"))
_POSE_HEADER = ("step", "x", "y", "theta")


def _fmt(headers) -> str:
    return " or ".join(",".join(h) for h in headers)


def _read_table(path: Path, headers) -> tuple[tuple, list]:
    """(header, [(line_number, {column: text})]) with the header one of ``headers`` as a set."""
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    try:
        with open(path, newline="") as f:
            rows = [(i, [c.strip() for c in r]) for i, r in enumerate(csv.reader(f), 1)]
    except (UnicodeDecodeError, csv.Error) as e:
        raise ValueError(f"{path}: not a readable CSV text file ({e})") from None
    rows = [(i, r) for i, r in rows if any(r)]
    if not rows:
        raise ValueError(f"{path}: empty file (expected a header {_fmt(headers)})")
    line, head = rows[0]
    if len(set(head)) != len(head):
        dup = sorted({h for h in head if head.count(h) > 1})
        raise ValueError(f"{path}: line {line}: repeated column(s) {dup}")
    match = [h for h in headers if set(h) == set(head)]
    if not match:
        best = max(headers, key=lambda h: len(set(h) & set(head)))  # the header it is nearest to
        unknown, missing = [h for h in head if h not in best], [h for h in best if h not in head]
        why = (
            "; ".join(
                filter(None, [unknown and f"unknown column(s) {unknown}", missing and f"missing column(s) {missing}"])
            )
            or f"columns {head}"
        )
        raise ValueError(f"{path}: line {line}: {why}; the header must be {_fmt(headers)}")
    out = []
    for i, r in rows[1:]:
        if len(r) != len(head):
            raise ValueError(f"{path}: line {i}: {len(r)} fields, the header has {len(head)} ({','.join(head)})")
        out.append((i, dict(zip(head, r))))
    if not out:
        raise ValueError(f"{path}: no data rows after the header")
    return tuple(match[0]), out


def _num(path, line, field, text) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{path}: line {line}: field {field!r}: not a number: {text!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{path}: line {line}: field {field!r}: not finite: {text!r}")
    return v


def _int(path, line, field, text) -> int:
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"{path}: line {line}: field {field!r}: not an integer: {text!r}") from None


def _label(path, line, field, text) -> str:
    if not text:
        raise ValueError(f"{path}: line {line}: field {field!r}: empty sensor label")
    return text


def _contiguous(path, rows, first):
    """Steps first, first + 1, ... in order; returns the rows' steps."""
    steps = []
    for k, (i, r) in enumerate(rows):
        s = _int(path, i, "step", r["step"])
        if s != first + k:
            raise ValueError(
                f"{path}: line {i}: field 'step': expected {first + k} (steps {first}, {first + 1}, ... "
                f"contiguous and in order), got {s}"
            )
        steps.append(s)
    return steps


def load_robot_folder(
    path, noise: NoiseModel | None = None, truth_frame: str = "other", *, max_step: float | None = None
) -> RobotLog:
    """Read a folder in the format of the module docstring into a validated :class:`RobotLog`.

    max_step: the longest plausible odometry step (m); None: derived from the log
    (:mod:`sensorcal_jax.io.robot_checks`), ``math.inf``: no check."""
    folder = Path(os.fspath(path))
    if not folder.is_dir():
        raise ValueError(f"{folder}: robot log folder not found")
    if noise is not None and not isinstance(noise, NoiseModel):
        raise ValueError(f"noise must be a NoiseModel or None, got {type(noise).__name__}")
    if truth_frame not in ("start", "other"):
        raise ValueError(f"truth_frame must be 'start' or 'other', got {truth_frame!r}")
    max_step = step_limit(max_step, "max_step")

    p = folder / "odometry.csv"
    head, rows = _read_table(p, ODOMETRY_HEADERS)
    _contiguous(p, rows, 1)
    cols = [c for c in ("rotation", "translation", "rotation2") if c in head]
    odometry = np.array([[_num(p, i, c, r[c]) for c in cols] for i, r in rows])
    T = len(odometry)
    relax = "load_robot_folder(..., max_step=M) or the config key data.folder_max_step (m; inf: no check)"
    check_steps(p, [i for i, _ in rows], "translation", odometry[:, 1], limit=max_step, relax=relax)

    p = folder / "sightings.csv"
    head, rows = _read_table(p, tuple(SIGHTING_HEADERS.values()))
    kind = next(k for k, h in SIGHTING_HEADERS.items() if set(h) == set(head))
    zcols = SIGHTING_HEADERS[kind][2:]
    ids, index, step, sensor, z = [], {}, [], [], []
    for i, r in rows:
        s = _int(p, i, "step", r["step"])
        if not 0 <= s <= T:
            raise ValueError(
                f"{p}: line {i}: field 'step': {s} is not a pose of the log (0..{T}, T = {T} odometry rows)"
            )
        if step and s < step[-1]:
            raise ValueError(f"{p}: line {i}: field 'step': {s} after {step[-1]} (steps must be non-decreasing)")
        lab = _label(p, i, "sensor", r["sensor"])
        vals = [_num(p, i, c, r[c]) for c in zcols]
        if kind != "relative_pose" and vals[0] <= 0:
            raise ValueError(f"{p}: line {i}: field 'range': must be > 0, got {r['range']!r}")
        if kind != "range":
            check_angles(p, [i], zcols[-1], vals[-1:])
        if lab not in index:
            index[lab] = len(ids)
            ids.append(lab)
        step.append(s)
        sensor.append(index[lab])
        z.append(vals)

    truth = None
    p = folder / "truth_sensors.csv"
    if p.exists():
        head, rows = _read_table(p, _TRUTH_HEADERS)
        tcols = [c for c in ("x", "y", "orientation") if c in head]
        truth = np.full((len(ids), len(tcols)), np.nan)
        line_of = {}
        for i, r in rows:
            lab = _label(p, i, "sensor", r["sensor"])
            if lab not in index:
                raise ValueError(f"{p}: line {i}: field 'sensor': {lab!r} is not a sensor of sightings.csv")
            if lab in line_of:
                raise ValueError(f"{p}: line {i}: field 'sensor': {lab!r} repeated (first on line {line_of[lab]})")
            line_of[lab] = i
            truth[index[lab]] = [_num(p, i, c, r[c]) for c in tcols]
        missing = [lab for lab in ids if lab not in line_of]
        if missing:
            raise ValueError(
                f"{p}: no row for sighted sensor(s) {missing} (give every sighted sensor a row, or remove the file)"
            )

    poses = None
    p = folder / "truth_poses.csv"
    if p.exists():
        _, rows = _read_table(p, (_POSE_HEADER,))
        _contiguous(p, rows, 0)
        if len(rows) != T + 1:
            raise ValueError(f"{p}: line {rows[-1][0]}: {len(rows)} poses, the log has T + 1 = {T + 1}")
        poses = np.array([[_num(p, i, c, r[c]) for c in _POSE_HEADER[1:]] for i, r in rows])

    return RobotLog(
        odometry=odometry,
        step=np.array(step, dtype=np.int64),
        sensor=np.array(sensor, dtype=np.int64),
        z=np.array(z, float),
        kind=kind,
        sensor_ids=tuple(ids),
        truth_sensors=truth,
        truth_frame=truth_frame,
        truth_poses=poses,
        noise=noise,
        source=str(folder),
        notes=sighting_notes(sensor, ids),
    )


def _write(path: Path, header, rows) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def save_robot_folder(log: RobotLog, path) -> None:
    """Write ``log`` as a folder (created if needed; existing files of the format are overwritten, and a
    ``truth_*.csv`` the log has no data for is removed so that the folder reads back as this log).

    The format numbers sensors in order of first sighting (as the simulator and the MRCLAM loader do);
    a log numbered otherwise reads back with its sensors renumbered that way (same labels and data)."""
    if not isinstance(log, RobotLog):
        raise ValueError(f"log must be a RobotLog, got {type(log).__name__}")
    labels = [str(s) for s in log.sensor_ids]
    bad = [s for s in labels if not s or s != s.strip()]
    if bad:
        raise ValueError(f"sensor_ids: labels must be non-empty without surrounding white space, got {bad}")
    if len(set(labels)) != len(labels):
        raise ValueError(f"sensor_ids: labels not unique as strings: {labels}")
    folder = Path(os.fspath(path))
    folder.mkdir(parents=True, exist_ok=True)
    r = lambda v: repr(float(v))
    u = np.asarray(log.odometry, float)
    _write(
        folder / "odometry.csv", ODOMETRY_HEADERS[u.shape[1] - 2], [[t + 1, *map(r, row)] for t, row in enumerate(u)]
    )
    _write(
        folder / "sightings.csv",
        SIGHTING_HEADERS[log.kind],
        [[int(s), labels[int(j)], *map(r, zr)] for s, j, zr in zip(log.step, log.sensor, np.asarray(log.z, float))],
    )
    for name, data, make in (
        (
            "truth_sensors.csv",
            log.truth_sensors,
            lambda t: (_TRUTH_HEADERS[t.shape[1] - 2], [[labels[j], *map(r, row)] for j, row in enumerate(t)]),
        ),
        ("truth_poses.csv", log.truth_poses, lambda t: (_POSE_HEADER, [[k, *map(r, row)] for k, row in enumerate(t)])),
    ):
        if data is None:
            (folder / name).unlink(missing_ok=True)
        else:
            _write(folder / name, *make(np.asarray(data, float)))
