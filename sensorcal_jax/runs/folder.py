"""Writing a run folder: the one place that writes ``config.resolved.yaml``, ``summary.json`` and
``provenance.json`` for every driver (what :func:`sensorcal_jax.runs.load_run` reads back).

A driver calls :func:`write_run_folder` with the resolved config when it starts (a failed run still shows what it
ran) and with the summary when it has one (again when a long run adds to it); the command line
(:func:`sensorcal_jax.runs.cli.run_driver`) adds the provenance of a finished single run.  A sweep's points carry
their provenance in ``point.json`` instead (:mod:`sensorcal_jax.runs.store`).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time

import yaml

from .store import REPO_ROOT, iso_time, provenance, write_json_atomic

__all__ = ["write_run_folder", "provenance_record", "CONFIG_FILE", "SUMMARY_FILE", "PROVENANCE_FILE"]

CONFIG_FILE, SUMMARY_FILE, PROVENANCE_FILE = "config.resolved.yaml", "summary.json", "provenance.json"


def write_run_folder(out: str, *, config: dict | None = None, summary: dict | None = None, provenance=None) -> str:
    """Write whichever of ``config`` (-> ``config.resolved.yaml``, keys in the config's order), ``summary``
    (-> ``summary.json``, indent 1, NumPy values as JSON) and ``provenance`` (-> ``provenance.json``) is given
    into the folder ``out`` (made when missing); JSON files are replaced atomically.  Returns ``out``."""
    os.makedirs(out, exist_ok=True)
    if config is not None:
        with open(os.path.join(out, CONFIG_FILE), "w") as f:
            yaml.safe_dump(config, f, sort_keys=False)
    if summary is not None:
        write_json_atomic(os.path.join(out, SUMMARY_FILE), summary)
    if provenance is not None:
        write_json_atomic(os.path.join(out, PROVENANCE_FILE), json.loads(json.dumps(provenance)))
    return out


def provenance_record(prog: str, argv, started: float) -> dict:
    """The provenance of a finished single run: the command, git commit and dirty files, package versions, host
    and machine, start / end time, wall seconds, load average -- what ``python -m experiments.report --collect``
    records beside the numbers."""
    p = provenance()
    try:
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.split("\n")
        dirty = sorted(line[3:] for line in dirty if line.strip())
    except (OSError, subprocess.SubprocessError):
        dirty = None
    args = list(sys.argv[1:] if argv is None else argv)
    ended = time.time()
    return {
        "git_commit": p["git_commit"],
        "git_dirty": p["git_dirty"],
        "dirty_files": dirty,
        "started": iso_time(started),
        "ended": iso_time(ended),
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


def write_provenance(out: str, prog: str, argv, started: float) -> None:
    """``out/provenance.json`` of a finished single run (:func:`provenance_record`)."""
    write_run_folder(out, provenance=provenance_record(prog, argv, started))
