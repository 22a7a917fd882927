"""Config loading for the experiment drivers: YAML in, validated nested dict out, unknown keys refused."""

from __future__ import annotations

import argparse
import copy
import math
import os
import sys
import time

import yaml

__all__ = [
    "load_config",
    "merge_defaults",
    "check_type",
    "ConfigError",
    "driver_parser",
    "config_from_args",
    "json_default",
    "enable_compile_cache",
    "run_driver",
    "raw_from_args",
    "print_aggregate",
    "print_checks",
]


class ConfigError(ValueError):
    pass


def load_config(path: str | os.PathLike) -> dict:
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ConfigError(f"config file {path!r} does not exist")
    with open(path) as f:
        try:
            cfg = yaml.safe_load(f)
        except yaml.YAMLError as e:
            raise ConfigError(f"config file {path!r} is not valid YAML: {e}") from None
    if cfg is None:
        cfg = {}
    if not isinstance(cfg, dict):
        raise ConfigError(f"config file {path!r}: top level must be a mapping, got {type(cfg).__name__}")
    return cfg


def merge_defaults(cfg: dict, defaults: dict, where: str = "") -> dict:
    """Recursively fill ``cfg`` from ``defaults``; any key not in ``defaults`` is an error.

    A dict default requires a dict (or None, meaning "use the defaults").  A leaf's value must
    have its default's type (:func:`check_type`): a boolean default takes true/false only, an
    integer default an integer (not a boolean, not a float), a float default any number (not a
    boolean), a string default a string, a list default a list; null is passed on (the driver
    decides what null means) and a default of ``None`` accepts any value.  Messages name the key.
    """
    out = copy.deepcopy(defaults)
    if cfg is None:
        return out
    if not isinstance(cfg, dict):
        raise ConfigError(f"config: {where or 'top level'} must be a mapping, got {cfg!r}")
    for k, v in cfg.items():
        key = f"{where}.{k}" if where else str(k)
        if k not in defaults:
            allowed = ", ".join(sorted(map(str, defaults)))
            raise ConfigError(f"config: unknown key {key!r} (allowed here: {allowed})")
        d = defaults[k]
        if isinstance(d, dict) and d.get("__open__") is not True:
            out[k] = merge_defaults(v, d, key)
        else:
            check_type(key, v, d)
            out[k] = copy.deepcopy(v)
    return out


def _kind(v) -> str:
    if isinstance(v, bool):
        return "true/false"
    if isinstance(v, str):
        return f"text {v!r}"
    return type(v).__name__


def check_type(key: str, value, default) -> None:
    """ConfigError naming ``key`` when ``value`` is not of ``default``'s kind (see :func:`merge_defaults`)."""
    if value is None or default is None:
        return
    hint = ""
    if isinstance(value, str):
        try:
            float(value)
            hint = " (quoted, or YAML read it as text: write 1.0e+3, not 1e3)"
        except ValueError:
            pass
    if isinstance(default, bool):
        ok, want = isinstance(value, bool), "true or false"
    elif isinstance(default, int):
        ok, want = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif isinstance(default, float):
        ok, want = isinstance(value, (int, float)) and not isinstance(value, bool), "a number"
    elif isinstance(default, str):
        ok, want = isinstance(value, str), "a string"
    elif isinstance(default, (list, tuple)):
        ok, want = isinstance(value, (list, tuple)), "a list"
    else:
        return
    if not ok:
        raise ConfigError(f"config: {key} must be {want}, got {_kind(value)}{hint}")


def driver_parser(prog: str, doc: str | None, config_dir: str, workers: bool = False) -> argparse.ArgumentParser:
    """The command line every ``python -m experiments.X CONFIG.yaml`` driver shares."""
    ap = argparse.ArgumentParser(prog=prog, description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", help=f"YAML config (see {config_dir})")
    ap.add_argument("--out", help="output directory (default runs/<config name>); a sweep's run store")
    ap.add_argument("--trials", type=int, help="override the number of trials")
    ap.add_argument("--seed", type=int, help="override the seed (a sweep's seed)")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key (dotted, e.g. algorithm.n_particles=32; the value read as YAML); repeatable",
    )
    if workers:
        ap.add_argument(
            "--workers",
            type=int,
            help="worker processes for the trials (default from config: 1); "
            "with --executor dask the number of Dask workers",
        )
    else:
        ap.add_argument("--workers", type=int, help="with --executor dask: the number of Dask workers (default 2)")
    ap.add_argument(
        "--executor",
        choices=("local", "dask"),
        default="local",
        help="how a sweep's points run (docs/sweeps.md): local (in-process, default) or dask",
    )
    ap.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="with --executor dask: an existing Dask scheduler instead of a LocalCluster",
    )
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def raw_from_args(args, sweep_workers: bool = False) -> dict:
    """``args.config`` loaded with the command-line overrides (--trials, --seed, --workers, --no-plots, --set)."""
    from experiments._sweep import parse_set, set_dotted

    raw = load_config(args.config)
    for key in ("trials", "seed", "workers"):
        if key == "workers" and sweep_workers:
            continue
        if getattr(args, key, None) is not None:
            raw[key] = getattr(args, key)
    if args.no_plots:
        raw.setdefault("output", {})["plots"] = False
    for item in getattr(args, "set", None) or []:
        set_dotted(raw, *parse_set(item))
    return raw


def _finish(cfg: dict, args) -> tuple[dict, str]:
    if cfg["name"] is None:
        cfg["name"] = os.path.splitext(os.path.basename(args.config))[0]
    return cfg, args.out or os.path.join("runs", cfg["name"])


def config_from_args(args, resolve) -> tuple[dict, str]:
    """Load ``args.config``, apply the command-line overrides, resolve; returns (cfg, out_dir)."""
    return _finish(resolve(raw_from_args(args)), args)


def json_default(o):
    """``json.dump(..., default=json_default)`` for the NumPy scalars and arrays in summaries."""
    import numpy as np

    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def enable_compile_cache():
    """JAX's persistent compile cache in ~/.cache/sensorcal_jax/jax (``SENSORCAL_NO_JAX_CACHE=1`` disables)."""
    if os.environ.get("SENSORCAL_NO_JAX_CACHE"):
        return
    import jax

    path = os.environ.get("SENSORCAL_JAX_CACHE", os.path.expanduser("~/.cache/sensorcal_jax/jax"))
    try:
        os.makedirs(path, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # the many small ones add up
    except Exception:  # an unwritable home must not stop a run
        pass


def run_driver(
    prog: str,
    doc: str | None,
    config_dir: str,
    resolve,
    run,
    report,
    argv=None,
    *,
    workers: bool = False,
    jax: bool = True,
) -> int:
    """The ``main`` of every driver: parse, resolve the config, ``run(cfg, out, progress)``, ``report(summary, out)``.

    A config whose ``sweep:`` holds ``grid`` / ``variants`` / ``seeds`` runs as a sweep instead
    (:func:`experiments._executors.run_sweep`, docs/sweeps.md): one point per resolved config, each in its own
    folder under ``--out``, and ``points.csv``; exit status 1 when a point failed.
    Exit status 0; 2 with one ``error:`` line for a bad config or bad data (any ValueError); 130 on Ctrl-C.
    ``jax=False`` skips the JAX compile cache (drivers that never import JAX).
    """
    from experiments._sweep import split_sweep

    args = driver_parser(prog, doc, config_dir, workers=workers).parse_args(argv)
    try:
        if args.executor == "local" and args.scheduler:
            raise ConfigError("--scheduler needs --executor dask")
        sweep_workers = args.executor == "dask" or not workers
        if not workers and args.workers is not None and args.executor != "dask":
            raise ConfigError("--workers needs --executor dask (this driver has no worker processes of its own)")
        raw = raw_from_args(args, sweep_workers=sweep_workers)
        base, spec = split_sweep(raw)
        if spec is not None:
            from experiments._executors import run_sweep

            if jax:
                enable_compile_cache()
            return run_sweep(
                args, base, spec, resolve, run, jax=jax, name=os.path.splitext(os.path.basename(args.config))[0]
            )
        if args.executor != "local":
            print(f"note: {args.config} has no sweep: (grid/variants/seeds); one run, in this process", file=sys.stderr)
        cfg, out = _finish(resolve(raw), args)
        if jax:
            enable_compile_cache()
        started = time.time()
        summary = run(cfg, out, progress=not args.quiet)
        write_provenance(out, prog, argv, started)
    except ValueError as e:  # ConfigError and the library's data validation errors
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "interrupted: no summary written for the unfinished run (a sweep reruns only its missing points)",
            file=sys.stderr,
        )
        return 130
    report(summary, out)
    return 0


def write_provenance(out: str, prog: str, argv, started: float) -> None:
    """``out/provenance.json`` of a finished single run (a sweep's points carry theirs in ``point.json``): the
    command, git commit and dirty files, package versions, host and machine, start / end time, wall seconds,
    load average -- what ``python -m experiments.report --collect`` records beside the numbers."""
    import json
    import platform
    import subprocess

    from experiments._store import _iso, provenance, write_json_atomic

    p = provenance()
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.split("\n")
        dirty = sorted(line[3:] for line in dirty if line.strip())
    except (OSError, subprocess.SubprocessError):
        dirty = None
    args = list(sys.argv[1:] if argv is None else argv)
    ended = time.time()
    rec = {
        "git_commit": p["git_commit"],
        "git_dirty": p["git_dirty"],
        "dirty_files": dirty,
        "started": _iso(started),
        "ended": _iso(ended),
        "exit_status": 0,
        "command": " ".join([prog, *args]),
        "argv": p["argv"] if argv is None else [prog.split()[-1], *args],
        "wall_s": round(ended - started, 3),
        "host": p["host"],
        "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores, {platform.system()} {platform.release()}",
        "load_average_end": " ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "python": p["python"],
        "versions": p["versions"],
    }
    write_json_atomic(os.path.join(out, "provenance.json"), json.loads(json.dumps(rec)))


def print_aggregate(agg: dict, keys, width: int = 24):
    """One ``key = value`` line per aggregate figure present (None and NaN skipped)."""
    for k in keys:
        v = agg.get(k)
        if v is not None and not (isinstance(v, float) and math.isnan(v)):
            print(f"  {k:>{width}s} = {v:.4g}")


def print_checks(checks: dict | None, indent: str = "  "):
    """One line per target check; a check marked not reproduced carries its reading."""
    for k, c in (checks or {}).items():
        note = "" if "reading" not in c else f" -- thesis target reported as not reproduced: {c['reading']}"
        print(f"{indent}check {k}: {'PASS' if c['pass'] else 'FAIL'} ({c['value']}, target {c['target']}){note}")
