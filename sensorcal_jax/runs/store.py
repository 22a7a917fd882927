"""The run store of a sweep: one folder per point under ``--out DIR``, ``DIR/points.csv`` (and ``.parquet``).

A point's folder holds what its driver writes (``config.resolved.yaml``, ``summary.json``, figures, ...) and
``point.json``: its overrides, seed, status (``ok`` / ``failed`` with the traceback), the flattened summary row
and provenance (git commit, package versions, host, start/end time).  ``point.json`` is written last and
atomically (a temporary file renamed over it), so a point counts as done exactly when its summary is complete;
a sweep rerun on the same DIR skips the points whose ``point.json`` says ``ok`` and runs the rest.  The table is
rebuilt from those records, one row per point of the sweep, in the sweep's order.

    python -m sensorcal_jax.runs compare A/points.csv B/points.csv   # equal but for the timing columns?
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import math
import os
import platform
import re
import shutil
import socket
import subprocess
import sys
import time
from importlib import metadata

from .config import ConfigError, json_default

# the checkout this package runs from (git commit and dirty files in the provenance)
REPO_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

__all__ = [
    "flatten",
    "write_json_atomic",
    "provenance",
    "iso_time",
    "RunStore",
    "new_record",
    "clear_point_dir",
    "read_table",
    "compare_tables",
    "TIMING",
    "REPO_ROOT",
]

# columns that measure time (differ between any two runs); compare_tables leaves them out
TIMING = re.compile(
    r"(^|[._])(wall_time|runtime|elapsed|duration|time|wall|seconds)(_s|_ms)?"
    r"(_(mean|sd|std|total|sum|max|min|median))?$|_(time|wall)_s$"
)


def flatten(d: dict, prefix: str = "") -> dict:
    """Nested mappings -> one level, keys joined with '.'; scalars kept, lists/arrays left out."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif v is None or isinstance(v, (bool, int, float, str)):
            out[key] = v
        elif hasattr(v, "item") and getattr(v, "ndim", 1) == 0:  # NumPy scalar
            out[key] = v.item()
    return out


def write_json_atomic(path: str, obj) -> None:
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1, default=json_default)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


@functools.lru_cache(maxsize=1)
def _static_provenance() -> dict:

    root = REPO_ROOT
    try:
        commit = (
            subprocess.run(
                ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
            ).stdout.strip()
            or None
        )
        dirty = bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
                cwd=root,
                capture_output=True,
                text=True,
                timeout=10,
            ).stdout.strip()
        )
    except (OSError, subprocess.SubprocessError):
        commit, dirty = None, None
    versions = {}
    for pkg in ("sensorcal_jax", "jax", "jaxlib", "numpy", "scipy", "blackjax", "dask", "distributed", "pyyaml"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return {
        "git_commit": commit,
        "git_dirty": dirty,
        "versions": versions,
        "python": platform.python_version(),
        "host": socket.gethostname(),
    }


def provenance() -> dict:
    return dict(_static_provenance(), pid=os.getpid(), argv=list(sys.argv))


def iso_time(t: float) -> str:
    """UTC ISO 8601 with milliseconds and a Z, as point.json and provenance.json write it."""
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t)) + f".{int(t % 1 * 1000):03d}Z"


class RunStore:
    """``DIR/<point id>/`` per point and ``DIR/points.csv``; ``points`` are the sweep's, in order."""

    def __init__(self, out: str, points, swept_keys):
        self.out, self.points, self.swept_keys = out, list(points), list(swept_keys)
        os.makedirs(out, exist_ok=True)
        self.records = {}
        for p in self.points:
            rec = self._load(p.id)
            if rec is not None:
                self.records[p.id] = rec

    def lock(self):
        """Hold DIR/sweep.lock (released when the process ends): a second sweep into DIR is refused."""
        import fcntl  # deferred: POSIX only: the lock of a run store

        f = open(os.path.join(self.out, "sweep.lock"), "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            holder = f.read().strip() or "unknown"
            f.close()
            raise ConfigError(
                f"--out {self.out}: another sweep (pid {holder}) is writing to it; wait for it or pick another --out"
            ) from None
        f.seek(0)
        f.truncate()
        f.write(str(os.getpid()))
        f.flush()
        self._lock = f
        # with the lock held no other sweep writes here: a table's temporary file is a killed writer's leftover
        for name in os.listdir(self.out):
            if name.startswith(("points.csv.tmp", "points.parquet.tmp")):
                os.remove(os.path.join(self.out, name))
        return f

    def refresh(self) -> None:
        """Pick up the records written to disk but not yet seen here (a worker's, or one an interrupt cut off)."""
        for p in self.points:
            if self.records.get(p.id, {}).get("status") != "ok":
                rec = self._load(p.id)
                if rec is not None:
                    self.records[p.id] = rec
                else:  # cleared for a rerun that did not finish
                    self.records.pop(p.id, None)

    def point_dir(self, pid: str) -> str:
        return os.path.join(self.out, pid)

    def _load(self, pid):
        path = os.path.join(self.point_dir(pid), "point.json")
        try:
            with open(path) as f:
                return json.load(f)
        except (OSError, ValueError):
            return None

    def done(self) -> set:
        return {pid for pid, r in self.records.items() if r.get("status") == "ok"}

    def todo(self):
        d = self.done()
        return [p for p in self.points if p.id not in d]

    def stale_folders(self) -> list[str]:
        ids = {p.id for p in self.points}
        return sorted(
            n for n in os.listdir(self.out) if os.path.isfile(os.path.join(self.out, n, "point.json")) and n not in ids
        )

    def add(self, rec: dict) -> None:
        self.records[rec["point"]] = rec
        path = os.path.join(self.point_dir(rec["point"]), "point.json")
        if not os.path.exists(path):  # the worker wrote it elsewhere (a cluster without this disk)
            os.makedirs(self.point_dir(rec["point"]), exist_ok=True)
            write_json_atomic(path, rec)

    def rows(self) -> list[dict]:
        rows = []
        for p in self.points:
            rec = self.records.get(p.id)
            if rec is None:
                continue
            row = {
                "point": p.id,
                **{k: p.overrides.get(k) for k in self.swept_keys},
                "seed": p.seed,
                "seed_index": p.seed_index,
                "status": rec["status"],
            }
            for k, v in rec.get("row", {}).items():
                row.setdefault(k, v)
            row["error"] = rec.get("error")
            rows.append(row)
        return rows

    def write_table(self) -> str:
        rows = self.rows()
        cols = list(dict.fromkeys(k for r in rows for k in r))
        if "error" in cols:  # last
            cols.remove("error")
            cols.append("error")
        path = os.path.join(self.out, "points.csv")
        tmp = path + f".tmp{os.getpid()}"
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(cols)
            for r in rows:
                w.writerow(["" if r.get(c) is None else _cell(r[c]) for c in cols])
        os.replace(tmp, path)
        try:
            import pyarrow  # noqa: F401  # deferred: pyarrow is optional (points.parquet only where installed)
        except ImportError:
            return path
        import pandas as pd  # deferred: pandas only when points.parquet is written

        pq = os.path.join(self.out, "points.parquet")
        pd.DataFrame(rows, columns=cols).to_parquet(pq + ".tmp", index=False)
        os.replace(pq + ".tmp", pq)
        return path


def _cell(v):
    if isinstance(v, float):
        return repr(v)  # round-trips exactly
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return v


def new_record(point, status: str, row: dict, started: float, ended: float, error=None, tb=None) -> dict:
    return {
        "point": point.id,
        "overrides": point.overrides,
        "seed": point.seed,
        "seed_index": point.seed_index,
        "status": status,
        "error": error,
        "traceback": tb,
        "row": row,
        "started": iso_time(started),
        "ended": iso_time(ended),
        "elapsed_s": ended - started,
        "provenance": provenance(),
    }


def clear_point_dir(store_out: str, pid: str) -> str:
    """An unfinished point's folder (what a killed run left) removed and made afresh."""
    d = os.path.join(store_out, pid)
    if os.path.isdir(d):
        shutil.rmtree(d)
    os.makedirs(d)
    return d


def read_table(path: str) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as f:
        r = list(csv.reader(f))
    return r[0], r[1:]


def compare_tables(a: str, b: str, ignore=TIMING) -> list[str]:
    """Differences between two points.csv files, cell by cell as written (exact), timing columns left out."""
    ca, ra = read_table(a)
    cb, rb = read_table(b)
    diffs = []
    ka = [c for c in ca if not ignore.search(c)]
    kb = [c for c in cb if not ignore.search(c)]
    if ka != kb:
        diffs.append(
            f"columns differ: only in {a}: {sorted(set(ka) - set(kb))}, only in {b}: {sorted(set(kb) - set(ka))}"
        )
    if len(ra) != len(rb):
        diffs.append(f"{len(ra)} rows in {a}, {len(rb)} in {b}")
    for i, (x, y) in enumerate(zip(ra, rb)):
        dx, dy = dict(zip(ca, x)), dict(zip(cb, y))
        for c in ka:
            if c in dy and dx[c] != dy[c] and not _both_nan(dx[c], dy[c]):
                diffs.append(f"row {i} ({dx.get('point')}) column {c}: {dx[c]!r} != {dy[c]!r}")
    return diffs


def _both_nan(x, y):
    try:
        return math.isnan(float(x)) and math.isnan(float(y))
    except ValueError:
        return False


def main(argv=None, prog="python -m sensorcal_jax.runs") -> int:

    ap = argparse.ArgumentParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("compare", help="compare two points.csv tables, timing columns left out")
    c.add_argument("a")
    c.add_argument("b")
    args = ap.parse_args(argv)
    diffs = compare_tables(args.a, args.b)
    cols, rows = read_table(args.a)
    if diffs:
        print("\n".join(diffs[:50]))
        print(f"{len(diffs)} difference(s)")
        return 1
    left = [c for c in cols if TIMING.search(c)]
    print(f"equal: {len(rows)} rows x {len(cols) - len(left)} columns (timing columns left out: {left})")
    return 0
