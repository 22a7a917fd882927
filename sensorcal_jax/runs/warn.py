"""Warnings of a run: every warning a run computes reaches the user once, in one line, in a single run and in a
sweep.

A summary's ``warnings`` is a list of ``{"kind", "message"}`` (and ``"value"``, a number, where the warning has
one: the R-hat that is too high).  A driver's ``run`` adds what it finds with :func:`add_warning` (particles that
have not mixed, a stop rule that ran out of draws); the Python warnings the library issues while the run runs
(``UserWarning`` and its subclasses: ``allow_unconnected``'s nodes sampled from the prior, an events file's
dropped rows, a device count that does not divide the chains) are caught by :func:`run_collecting` and added the
same way, each message once, as one line without its source line.  Other categories (deprecations, NumPy's
runtime warnings) go on to Python's filters as before.

Where they go: ``summary.json`` keeps them; a single run prints each as one ``warning: MESSAGE`` line on stderr
after its report (``--quiet`` hides progress, never a warning); a sweep's ``point.json`` keeps them, its
``points.csv`` has ``n_warnings`` and ``warnings`` (the kinds) per point, and its closing lines count the points
per kind (:func:`sweep_lines`).
"""

from __future__ import annotations

import math
import os
import sys
import warnings

from .folder import SUMMARY_FILE, write_run_folder

__all__ = ["add_warning", "one_line", "run_collecting", "print_warnings", "warning_columns", "sweep_lines"]


def one_line(text) -> str:
    """``text`` with its line breaks and runs of blanks as single spaces."""
    return " ".join(str(text).split())


def add_warning(summary: dict, kind: str, message: str, value: float | None = None) -> dict:
    """Append the warning to ``summary["warnings"]`` unless it is there already; returns ``summary``."""
    entry = {"kind": kind, "message": one_line(message)}
    if value is not None:
        entry["value"] = float(value)
    have = summary.setdefault("warnings", [])
    if not any(w.get("kind") == kind and w.get("message") == entry["message"] for w in have):
        have.append(entry)
    return summary


def run_collecting(run, cfg: dict, out: str, progress: bool) -> dict:
    """``run(cfg, out, progress=progress)`` with the library's UserWarnings caught into the summary's
    ``warnings`` (summary.json rewritten when that added one); other warnings are passed on to Python's filters,
    once per place that issued them."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UserWarning)  # every run, not once per process: each point gets its own
        summary = run(cfg, out, progress=progress)
    n, registry = len(summary.get("warnings", [])), {}
    for w in caught:
        if issubclass(w.category, UserWarning):
            add_warning(summary, w.category.__name__, str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, registry=registry, source=w.source)
    if len(summary.get("warnings", [])) > n and os.path.exists(os.path.join(out, SUMMARY_FILE)):
        write_run_folder(out, summary=summary)
    return summary


def print_warnings(summary: dict | None, file=None) -> None:
    """One ``warning: MESSAGE`` line per warning of ``summary``, on stderr."""
    for w in (summary or {}).get("warnings", []):
        print(f"warning: {w['message']}", file=file or sys.stderr)


def warning_columns(summary: dict) -> dict:
    """A sweep point's flag columns: ``n_warnings`` and ``warnings`` (its kinds, ``;``-separated)."""
    ws = summary.get("warnings", [])
    return {"n_warnings": len(ws), "warnings": ";".join(dict.fromkeys(w["kind"] for w in ws)) or None}


def sweep_lines(records: list[dict]) -> list[str]:
    """The sweep's closing lines about warnings: how many points warned, then per kind the number of points,
    the range of its values and one point's message."""
    ok = [r for r in records if r.get("status") == "ok"]
    warned = [r for r in ok if r.get("warnings")]
    if not warned:
        return []
    lines = [f"warnings: {len(warned)} of {len(ok)} point(s) warned (points.csv columns n_warnings, warnings)"]
    kinds: dict[str, list] = {}
    for r in warned:
        for w in r["warnings"]:
            kinds.setdefault(w["kind"], []).append((r["point"], w))
    for kind, items in kinds.items():
        points = dict.fromkeys(p for p, _ in items)
        values = [
            w["value"] for _, w in items if isinstance(w.get("value"), (int, float)) and not math.isnan(w["value"])
        ]
        span = f", values {min(values):.3g} to {max(values):.3g}" if values else ""
        pid, first = items[0]
        lines.append(f"  {kind}: {len(points)} point(s){span}; e.g. {pid}: {first['message']}")
    return lines
