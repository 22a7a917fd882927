"""Executors of a sweep's points: ``local`` (in-process, one after another) and ``dask`` (dask.distributed).

Both call :func:`execute_point` on the same tasks (the point's raw config, its folder), so they give the same
numbers for the same config and seeds; a point that raises is recorded as ``failed`` with its traceback and
the other points go on.  :func:`run_sweep` is what ``run_driver`` calls for a config with a ``sweep:`` block.
"""

from __future__ import annotations

import copy
import importlib
import json
import logging
import os
import sys
import time
import traceback

from .config import ConfigError, enable_compile_cache, json_default, run_folder
from .store import RunStore, clear_point_dir, flatten, iso_time, new_record, provenance, write_json_atomic
from .sweep import apply_overrides, check_keys, expand
from .warn import run_collecting, sweep_lines, warning_columns

__all__ = ["execute_point", "run_local", "run_dask", "run_sweep", "importable"]


def importable(fn):
    """``fn`` itself, or when it was defined in ``__main__`` (``python -m experiments.X``) the same function of
    the module imported by its name, so Dask can send it to a worker by reference."""
    if getattr(fn, "__module__", None) != "__main__":
        return fn
    spec = getattr(sys.modules["__main__"], "__spec__", None)
    if spec is None or not spec.name:
        return fn
    return getattr(importlib.import_module(spec.name), fn.__name__)


def execute_point(task: dict) -> dict:
    """Resolve and run one point into its folder; the ``point.json`` record, written atomically, last."""

    point, out = task["point"], task["out"]
    d = clear_point_dir(out, point.id)
    if task.get("jax", True):
        enable_compile_cache()
    t0 = time.time()
    try:
        cfg = task["resolve"](task["raw"])
        if cfg.get("name") is None:
            cfg["name"] = task["name"]
        t1 = time.perf_counter()
        summary = run_collecting(task["run"], cfg, d, progress=False)
        run_s = time.perf_counter() - t1
        row = flatten(json.loads(json.dumps(summary, default=json_default)))
        row.update(warning_columns(summary))  # the per-point flag (lists are not columns)
        rec = new_record(point, "ok", row, t0, time.time())
        rec["run_s"] = run_s  # the driver's own work, for the overhead figure in sweep.json
        rec["warnings"] = summary.get("warnings", [])
    except Exception as e:  # the point failed; the sweep goes on
        rec = new_record(
            point, "failed", {}, t0, time.time(), error=f"{type(e).__name__}: {e}", tb=traceback.format_exc()
        )
    write_json_atomic(os.path.join(d, "point.json"), rec)
    return rec


class _Table:
    """Rewrites points.csv at most every ``every`` seconds, and at the end."""

    def __init__(self, store, every=2.0):
        self.store, self.every, self.last = store, every, 0.0

    def add(self, rec):
        self.store.add(rec)
        if time.monotonic() - self.last > self.every:
            self.flush()

    def flush(self, refresh=False):
        if refresh:
            self.store.refresh()
        self.store.write_table()
        self.last = time.monotonic()


def _bar(n, progress, desc):
    if not progress:
        return None
    from tqdm import tqdm  # deferred: tqdm only when a sweep shows progress

    return tqdm(total=n, desc=desc, unit="point", mininterval=0.5)


def run_local(tasks, store, progress=True):
    stats = {"n_workers": 1}
    table, bar = _Table(store), _bar(len(tasks), progress, "sweep points")
    try:
        for t in tasks:
            table.add(execute_point(t))
            if bar:
                bar.update()
    finally:
        if bar:
            bar.close()
        table.flush(refresh=True)
    return stats


def run_dask(tasks, store, progress=True, workers=None, scheduler=None):
    try:
        from distributed import Client, LocalCluster, as_completed  # deferred: dask is optional (the [dask] extra)
    except ImportError:
        raise ConfigError("--executor dask needs dask.distributed: pip install -e '.[dask]'") from None
    cluster, t0 = None, time.perf_counter()
    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except OSError as e:
            raise ConfigError(f"--scheduler {scheduler}: cannot connect ({e})") from None
    else:
        cluster = LocalCluster(
            n_workers=workers or 2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        client = Client(cluster)
    stats = {"cluster_start_s": time.perf_counter() - t0, "n_workers": len(client.scheduler_info().get("workers", {}))}
    table, bar = _Table(store), _bar(len(tasks), progress, "sweep points (dask)")
    futures = []
    try:
        futures = client.map(execute_point, tasks, pure=False, key=[f"point-{t['point'].id}" for t in tasks])
        by_key = {f.key: t for f, t in zip(futures, tasks)}
        for fut in as_completed(futures):
            try:
                rec = fut.result()
            except Exception as e:  # the worker died under the point (killed, out of memory): record it here
                t = by_key[fut.key]
                now = time.time()
                rec = new_record(
                    t["point"], "failed", {}, now, now, error=f"{type(e).__name__}: {e}", tb=traceback.format_exc()
                )
            table.add(rec)
            if bar:
                bar.update()
    finally:
        if bar:
            bar.close()
        try:
            client.cancel(futures)
            client.close()
            if cluster is not None:
                cluster.close()
        except Exception:  # shutting down after Ctrl-C: the cluster may already be gone
            pass
        table.flush(refresh=True)  # after the workers stopped: the points they finished meanwhile are in
    return stats


def _log_invocation(out, args, points, todo, store, wall, started, stats):
    """Append this invocation to DIR/sweep.json: what ran, on which executor, and the overhead per point."""

    ran = [store.records[p.id] for p in todo if p.id in store.records]
    own = sum(r.get("run_s") or 0.0 for r in ran)
    entry = {
        "config": os.path.abspath(args.config),
        "executor": args.executor,
        "workers": args.workers,
        "scheduler": args.scheduler,
        "n_points": len(points),
        "n_to_run": len(todo),
        "n_ran": len(ran),
        "n_failed": sum(r["status"] != "ok" for r in ran),
        "started": iso_time(started),
        "wall_s": wall,
        "points_run_s": own,
        **stats,
        "provenance": provenance(),
    }
    # overhead per point: the wall time beyond the points' own run() time, per worker (local: one worker)
    n = stats.get("n_workers") or 1
    entry["overhead_per_point_s"] = (wall - own / n) / len(ran) if ran else None
    path = os.path.join(out, "sweep.json")
    try:
        with open(path) as f:
            log = json.load(f)
    except (OSError, ValueError):
        log = {"invocations": []}
    log["invocations"].append(entry)
    write_json_atomic(path, log)


def run_sweep(args, base: dict, spec: dict, resolve, run, *, name: str, jax: bool = True) -> int:
    """Expand ``spec``, check every point resolves, run the missing ones, write the table; the exit status."""
    t0, started = time.perf_counter(), time.time()  # the overhead counts the checks of every point too
    points = expand(spec, base.get("seed", 0) if base.get("seed") is not None else 0)
    try:  # swept keys are checked against the config without its points, or (when that alone is not
        # valid, e.g. every variant sets data.file) against the first point's
        base_cfg = resolve(copy.deepcopy(base))
    except ConfigError:
        base_cfg = None
    if base_cfg is not None:
        check_keys(points, base_cfg)
    for p in points:  # every point's config is checked before anything runs
        try:
            cfg = resolve(apply_overrides(base, dict(p.overrides, seed=p.seed)))
        except ConfigError as e:
            raise ConfigError(f"{e} (in the sweep point {p.overrides}, seed {p.seed})") from None
        if base_cfg is None:
            base_cfg = cfg
            check_keys(points, base_cfg)
    out = run_folder(base_cfg.get("name") or name, args.out)
    swept = list(dict.fromkeys(k for p in points for k in p.overrides))
    store = RunStore(out, points, swept)
    store.lock()
    todo = store.todo()
    stale = store.stale_folders()
    print(
        f"sweep: {len(points)} point(s) into {out}: {len(points) - len(todo)} done, {len(todo)} to run"
        f" ({args.executor})" + (f"; {len(stale)} folder(s) of other points left alone" if stale else ""),
        file=sys.stderr,
    )
    res, rn = (resolve, run) if args.executor == "local" else (importable(resolve), importable(run))
    tasks = [
        {
            "point": p,
            "out": out,
            "name": name,
            "resolve": res,
            "run": rn,
            "jax": jax,
            "raw": apply_overrides(base, dict(p.overrides, seed=p.seed)),
        }
        for p in todo
    ]
    stats = {}
    try:
        if args.executor == "local":
            stats = run_local(tasks, store, progress=not args.quiet)
        else:
            stats = run_dask(tasks, store, progress=not args.quiet, workers=args.workers, scheduler=args.scheduler)
    finally:
        _log_invocation(out, args, points, todo, store, time.perf_counter() - t0, started, stats or {})
    ids = {p.id for p in points}
    records = [r for r in store.records.values() if r["point"] in ids]
    failed = [r for r in records if r["status"] != "ok"]
    print(f"wrote {os.path.join(out, 'points.csv')}: {len(points) - len(failed)} ok, {len(failed)} failed")
    for r in failed:
        print(f"  failed {r['point']}: {r['error']} (traceback in {os.path.join(out, r['point'], 'point.json')})")
    for line in sweep_lines(records):  # the points' warnings, counted per kind (each point's are in its point.json)
        print(line)
    return 1 if failed else 0
