"""The command line every driver shares: ``python -m experiments.X CONFIG.yaml [--out DIR] [--trials N] [--seed S]
[--set KEY=VALUE ...] [--executor local|dask] [--workers N] [--scheduler ADDR] [--no-plots] [--quiet]``.

:class:`Driver` declares a driver (its resolve, run and report) once: ``Driver.main`` is its command line and
calling it runs a config from Python.  :func:`run_driver` is that ``main``: parse, load the config with the
overrides, resolve it, run it once (writing ``provenance.json`` beside the driver's files) or as a sweep
(:mod:`sensorcal_jax.runs.executors`).
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from .config import ConfigError, check_seed, enable_compile_cache, load_config, run_folder
from .executors import run_sweep
from .folder import write_provenance
from .sweep import parse_set, set_dotted, split_sweep
from .warn import print_warnings, run_collecting

__all__ = ["Driver", "driver_parser", "raw_from_args", "config_from_args", "run_driver", "name_the_file"]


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
    ap.add_argument(
        "--quiet", action="store_true", help="no progress (bars, per-trial lines); warnings are still printed"
    )
    return ap


def raw_from_args(args, sweep_workers: bool = False) -> dict:
    """``args.config`` loaded with the command-line overrides (--trials, --seed, --workers, --no-plots, --set)."""
    raw = load_config(args.config)
    if getattr(args, "seed", None) is not None and args.seed < 0:
        raise ConfigError(f"--seed {args.seed}: the seed must be an integer >= 0")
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
    check_seed(cfg)
    return cfg, run_folder(cfg["name"], args.out)


def config_from_args(args, resolve) -> tuple[dict, str]:
    """Load ``args.config``, apply the command-line overrides, resolve; returns (cfg, out_dir)."""
    return _finish(resolve(raw_from_args(args)), args)


def name_the_file(message: str, path: str) -> str:
    """A config error's ``config: KEY ...`` as ``PATH: KEY ...``: the command line names the file it read."""
    return f"{path}: {message[len('config: ') :]}" if message.startswith("config: ") else message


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
    (:func:`sensorcal_jax.runs.executors.run_sweep`, docs/sweeps.md): one point per resolved config, each in its own
    folder under ``--out``, and ``points.csv``; exit status 1 when a point failed.
    Every warning the run computes or the library issues is printed once, one ``warning:`` line each on stderr
    after the report (``--quiet`` hides progress only), and kept in ``summary.json``'s ``warnings``
    (:mod:`sensorcal_jax.runs.warn`).
    Exit status 0; 2 with one ``error:`` line for a bad config or bad data (any ValueError; a config error names
    the config file: ``error: configs/x.yaml: data.n_sensors must be ...``); 130 on Ctrl-C.
    ``jax=False`` skips the JAX compile cache (drivers that never import JAX).
    """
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
        summary = run_collecting(run, cfg, out, progress=not args.quiet)
        write_provenance(out, prog, argv, started)
    except ValueError as e:  # ConfigError and the library's data validation errors
        print(f"error: {name_the_file(str(e), args.config)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "interrupted: no summary written for the unfinished run (a sweep reruns only its missing points)",
            file=sys.stderr,
        )
        return 130
    report(summary, out)
    print_warnings(summary)  # after the report, each once, --quiet or not
    return 0


@dataclass(frozen=True)
class Driver:
    """One experiment driver, declared once: its config's ``resolve`` (raw dict -> resolved dict, ConfigError
    naming the key), its ``run(cfg, out_dir, progress) -> summary`` (writing the run folder), its ``report(summary,
    out)`` (the lines printed after a command-line run).  :meth:`main` is its command line (:func:`run_driver`);
    calling it runs a config from Python and returns the summary::

        from experiments.pslp import DRIVER
        summary = DRIVER("configs/pslp/quick.yaml", out="runs/pslp-quick", overrides={"trials": 1})
    """

    module: str
    doc: str | None
    config_dir: str
    resolve: Callable[[dict], dict]
    run: Callable[..., dict]
    report: Callable[[dict, str], None]
    workers: bool = False
    jax: bool = True

    @property
    def prog(self) -> str:
        return f"python -m {self.module}"

    def main(self, argv=None) -> int:
        """The command line: ``python -m MODULE CONFIG.yaml [--out DIR] ...``; the exit status."""
        return run_driver(
            self.prog,
            self.doc,
            self.config_dir,
            self.resolve,
            self.run,
            self.report,
            argv,
            workers=self.workers,
            jax=self.jax,
        )

    def __call__(self, config, out: str | None = None, *, overrides: dict | None = None, progress: bool = False):
        """Run ``config`` (a YAML path or a raw mapping) once with the dotted ``overrides`` into ``out`` (default
        ``runs/<name>``), provenance.json included, as the command line does; returns the summary (its
        ``warnings``, printed once each on stderr, :mod:`sensorcal_jax.runs.warn`).  A config
        with a ``sweep:`` block is the command line's (``--out`` holds a run store)."""

        path = os.fspath(config) if isinstance(config, (str, os.PathLike)) else None
        raw = load_config(path) if path is not None else copy.deepcopy(dict(config))
        for key, value in (overrides or {}).items():
            set_dotted(raw, key, value, where="overrides")
        if split_sweep(raw)[1] is not None:
            raise ConfigError(f"config: a sweep: block; run it with {self.prog} CONFIG --out DIR")
        cfg = self.resolve(raw)
        if cfg.get("name") is None:
            cfg["name"] = os.path.splitext(os.path.basename(path))[0] if path else "run"
        check_seed(cfg)
        out = run_folder(cfg["name"], out and os.fspath(out))
        if self.jax:
            enable_compile_cache()
        started = time.time()
        summary = run_collecting(self.run, cfg, out, progress=progress)
        print_warnings(summary)
        args = [path or "<mapping>", "--out", out]
        for key, value in (overrides or {}).items():
            args += ["--set", f"{key}={value!r}"]
        write_provenance(out, self.prog, args, started)
        return summary
