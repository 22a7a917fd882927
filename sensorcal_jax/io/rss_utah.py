"""The Utah/Patwari 44-node indoor network (Patwari et al. 2003, the thesis' [96]) as an :class:`RSSProblem`.

The folder (``shared/data/utah44``, its README says where it comes from):

==================  ===================================================================================
``means.txt``       N x N whitespace-separated dB, row = transmitter, column = receiver, relative to the
                    transmit power; the diagonal (0.00) is "no measurement", and so would be an
                    off-diagonal entry of exactly 0.00 (skipped, not read as 0 dB)
``deviceLocs.mat``  MATLAB file, key ``deviceLocs``: N x 2 true positions in metres, row k = device k + 1
==================  ===================================================================================

Nodes are named ``"1"`` .. ``"N"`` (device numbers); the readings run row by row (transmitter 1 to receivers
2, 3, ..., then transmitter 2, ...).  ``deviceLocs`` is the truth.  Anchors: ``"corners"`` takes, for each
corner of the bounding box of all device locations, the device nearest to it (:func:`corner_anchors`): a
setup choice that uses the layout of the deployment, after which those four positions count as known; or a
list of device names / numbers.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import scipy.io

from .rss import RSSProblem, parse_number

__all__ = ["load_utah44", "corner_anchors", "read_utah_means", "read_device_locs"]


def corner_anchors(positions) -> np.ndarray:
    """Indices of the devices nearest to the corners of the bounding box of ``positions`` (N, 2), in the
    order (xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax); ties go to the lower index."""
    p = np.asarray(positions, float)
    (x0, y0), (x1, y1) = p.min(0), p.max(0)
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    return np.array([int(np.argmin(np.hypot(*(p - c).T))) for c in corners], np.int64)


def read_device_locs(path: Path) -> np.ndarray:
    """The (N, 2) float positions of ``deviceLocs.mat``."""
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    try:
        mat = scipy.io.loadmat(path)
    except Exception as e:  # scipy raises ValueError, OSError or its own MatReadError on a damaged file
        raise ValueError(f"{path}: not a readable MATLAB file ({e})") from None
    if "deviceLocs" not in mat:
        keys = sorted(k for k in mat if not k.startswith("__"))
        raise ValueError(f"{path}: no variable 'deviceLocs' (it holds {keys})")
    locs = np.asarray(mat["deviceLocs"])
    if locs.dtype.kind not in "iuf" or locs.ndim != 2 or locs.shape[1] != 2 or locs.shape[0] < 3:
        raise ValueError(f"{path}: deviceLocs: expected an N x 2 numeric array (N >= 3), got {locs.dtype} {locs.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(locs), axis=1))
    if bad.size:
        raise ValueError(f"{path}: deviceLocs: row {bad[0] + 1} (device {bad[0] + 1}) is not finite")
    return locs.astype(np.float64)


def read_utah_means(path: Path, n: int) -> np.ndarray:
    """The (n, n) matrix of ``means.txt``: square, numeric, with n rows (the devices of ``deviceLocs.mat``)."""
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    try:
        text = path.read_text()
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not a text file ({e})") from None
    rows = [(i, line.split()) for i, line in enumerate(text.splitlines(), 1) if line.strip()]
    if len(rows) != n:
        raise ValueError(f"{path}: {len(rows)} rows, but deviceLocs.mat has {n} devices (the matrix is N x N)")
    m = np.empty((n, n))
    for r, (i, tokens) in enumerate(rows):
        if len(tokens) != n:
            raise ValueError(f"{path}: line {i} (transmitter {r + 1}): {len(tokens)} columns, expected {n} (N x N)")
        for c, tok in enumerate(tokens):
            where = f"{path}: line {i} (transmitter {r + 1})"
            field = f"column {c + 1} (receiver {c + 1})"
            m[r, c] = parse_number(where, field, tok, finite=r != c)  # the diagonal is not a reading
    return m


def _named_anchors(where: str, anchors, n: int) -> np.ndarray:
    if isinstance(anchors, (str, bytes)) or not hasattr(anchors, "__iter__"):
        raise ValueError(f"{where}: anchors: 'corners' or a list of device names/numbers, got {anchors!r}")
    out = []
    for a in anchors:
        text = str(a).strip()
        if isinstance(a, bool) or not isinstance(a, (str, int, np.integer)) or not text.isdigit():
            raise ValueError(f"{where}: anchors: {a!r} is not a device name/number (1..{n})")
        if not 1 <= int(text) <= n:
            raise ValueError(f"{where}: anchors: device {a!r} is not one of 1..{n}")
        if int(text) - 1 in out:
            raise ValueError(f"{where}: anchors: device {a!r} listed twice")
        out.append(int(text) - 1)
    return np.array(out, np.int64)


def load_utah44(path, *, anchors="corners", allow_unconnected=False) -> RSSProblem:
    """Read the Utah/Patwari folder (module docstring) into a validated :class:`RSSProblem`."""
    d = Path(os.fspath(path))
    if not d.is_dir():
        raise ValueError(f"{d}: Utah data folder not found (expected means.txt and deviceLocs.mat in it)")
    locs = read_device_locs(d / "deviceLocs.mat")
    n = locs.shape[0]
    m = read_utah_means(d / "means.txt", n)
    off = ~np.eye(n, dtype=bool)
    tx, rx = np.nonzero(off & (m != 0.0))  # row-major: transmitter 1's readings first
    if isinstance(anchors, str) and anchors == "corners":
        idx = corner_anchors(locs)
        if len(set(idx.tolist())) != 4:
            raise ValueError(f"{d}: anchors: corners: two corners share their nearest device ({(idx + 1).tolist()})")
    else:
        idx = _named_anchors(str(d), anchors, n)
    is_anchor = np.zeros(n, bool)
    is_anchor[idx] = True
    ap = np.where(is_anchor[:, None], locs, np.nan)
    names = tuple(str(k + 1) for k in range(n))
    return RSSProblem.from_arrays(
        names, tx, rx, m[tx, rx], is_anchor, ap, truth=locs, source=str(d), allow_unconnected=allow_unconnected
    )
