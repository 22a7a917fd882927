"""Plausibility checks of robot log files, shared by the loaders (``robot_files``, ``plaza``).

A number can be well formed and still physically impossible: a bearing of 194.1 (degrees, not
radians), an odometry step of 1e9 m.  These checks turn such rows into a ``ValueError`` naming the
file, the line and the field, with the bound that was broken and how to relax it.

The odometry bound is derived from the log itself, not fixed:

* with pose times (Plaza): a row's step may not exceed ``SPEED_FACTOR`` (10) x the log's robust top
  speed x the row's time span, the robust top speed being the 99th percentile (``method="lower"``: an
  observed value, so one wild row of a short log is not its own reference) of the rows' speeds.
  Plaza2: 99th percentile 4.54 m/s, fastest row 4.81 m/s (1.06 x): bound 45 m/s.
* without times (the generic folder, whose poses can be far apart in time, e.g. MRCLAM's poses at
  sighting times): a step may not exceed ``STEP_FACTOR`` (100) x the 99th percentile of the log's
  non-zero step lengths.  Measured on MRCLAM Dataset 1 (robots 1-5, whole logs and first 300
  sightings) the longest step is 1.8-42 x that percentile (robot 5's whole log: a 2.5 m stretch
  without a sighting), so 100 leaves a margin of 2.4 over the worst real log.

Both detect a wild row when such rows are under about 1 % of the log (more of them become the
reference).  A log that breaks the bound for real is loaded with an explicit bound (``max_step`` in m
or ``max_speed`` in m/s; ``math.inf`` turns the check off).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["SPEED_FACTOR", "STEP_FACTOR", "QUANTILE", "step_limit", "check_steps", "check_angles", "sighting_notes"]

SPEED_FACTOR = 10.0
STEP_FACTOR = 100.0
QUANTILE = 0.99
_PCT = f"{QUANTILE * 100:g}th-percentile"


def step_limit(limit, name: str) -> float | None:
    """A loader's bound argument checked: None (derived from the log) or a number > 0 (``math.inf``: no check)."""
    if limit is None:
        return None
    if isinstance(limit, bool) or not isinstance(limit, (int, float, np.floating)) or not limit > 0:
        raise ValueError(f"{name} must be a number > 0 (math.inf: no check) or None (derived), got {limit!r}")
    return float(limit)


def _robust_top(values) -> float:
    """The 99th percentile of the positive values (an observed one), 0.0 when there is none."""
    v = np.asarray(values, float)
    v = v[v > 0]
    return float(np.quantile(v, QUANTILE, method="lower")) if v.size else 0.0


def check_steps(path, lines, field, lengths, *, dt=None, limit=None, relax=""):
    """Raise on the first row whose step length ``|lengths[i]|`` (m) is beyond the plausible bound.

    ``dt`` (s) per row, when the log has times: the bound is a speed, ``limit`` (m/s) or derived;
    without: a length, ``limit`` (m) or derived (the module docstring); ``limit`` as checked by
    :func:`step_limit`.  ``relax``: how the caller passes ``limit`` (named in the message)."""
    length = np.abs(np.asarray(lengths, float))
    if limit is not None and math.isinf(limit):
        return
    if dt is None:
        per, factor, what, unit = np.ones_like(length), STEP_FACTOR, "step", "m"
        top = _robust_top(length)
    else:
        per, factor, what, unit = np.asarray(dt, float), SPEED_FACTOR, "speed", "m/s"
        with np.errstate(divide="ignore", invalid="ignore"):
            speed = np.where(length > 0, length / per, 0.0)
        top = _robust_top(speed[np.isfinite(speed)])
    rate = limit if limit is not None else factor * top
    bad = np.flatnonzero(length > rate * per)
    if not bad.size:
        return
    i = int(bad[0])
    why = (
        f"the bound {rate:.6g} {unit} given"
        if limit is not None
        else f"the bound is {factor:g} x the log's {_PCT} {what} {top:.6g} {unit} = {rate:.6g} {unit}"
    )
    step = f"a step of {length[i]:.6g} m" + ("" if dt is None else f" in {per[i]:.3g} s")
    raise ValueError(
        f"{path}: line {lines[i]}: field {field!r}: {step} is longer than the robot could move ({why}); "
        f"if it is real, relax it with {relax}"
    )


def check_angles(path, lines, field, angles) -> None:
    """Raise on the first angle (rad) beyond 2 pi in magnitude: most likely a value in degrees."""
    a = np.asarray(angles, float)
    bad = np.flatnonzero(np.abs(a) > 2 * np.pi)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{path}: line {lines[i]}: field {field!r}: {a[i]} is beyond 2 pi in magnitude "
            f"(in degrees? angles are in radians)"
        )


def sighting_notes(sensor, sensor_ids) -> dict:
    """Counted facts of a log's sightings that are not drops: the sensors sighted exactly once (kept)."""
    counts = np.bincount(np.asarray(sensor, int), minlength=len(sensor_ids))
    return {"sensors_sighted_once": [sensor_ids[j] for j in np.flatnonzero(counts == 1)]}
