"""Condensing a run folder into a results file (``python -m experiments.report --collect RUN_DIR --name NAME``).

A driver's run folder (``summary.json``, ``config.resolved.yaml``; a sweep point's ``point.json``; a sweep's
``points.csv`` and ``sweep.json``; or a ``provenance.json`` written beside the run) becomes
``experiments/results/NAME.json``: the run's ``checks`` verbatim, the summary without its per-trial parts, the
resolved config's key facts and the provenance (commit, date, host); the catalog entry ``NAME``
(``experiments/results/_catalog.json``) adds what a run cannot know: the thesis' numbers, the figure, the evidence
for a miss, and which summary fields become the report's rows (``rows``: ``{check}`` or ``{quantity, path}``,
a path being dict keys, list indices, ``{key: value}`` selecting the list element that matches, or
``{"__mean__": column, key: value}`` averaging a column over a sweep's matching points).  A run folder without
provenance is said to be so, with the last commit before its summary was written.
"""

from __future__ import annotations

import csv
import datetime as _dt
import json
import os
import subprocess

import yaml

from experiments._report import CATALOG, ROOT, ReportError, validate

DROP = {"posterior_mean", "posterior_cov", "per_sensor_error", "per_trial", "hamming", "trials_detail"}
DROP |= {"sensor_mean", "sensor_cov", "covered_90", "rhat_trace"}  # per-node maps
MAX_LIST = 40


def condense(obj, depth: int = 0):
    """A summary without its large parts: per-trial records and arrays dropped, short lists kept."""
    if isinstance(obj, dict):
        return {
            k: condense(v, depth + 1)
            for k, v in obj.items()
            if k not in DROP and not (isinstance(v, list) and len(v) > MAX_LIST)
        }
    if isinstance(obj, list):
        return [condense(v, depth + 1) for v in obj]
    return obj


def lookup(obj, path, where: str):
    """``path``: a list of dict keys, list indices, or ``{key: value}`` selecting the list element that matches."""
    cur = obj
    for step in path:
        if isinstance(step, dict) and "__mean__" in step and isinstance(cur, list):  # mean of a column over rows
            col, match = step["__mean__"], {k: v for k, v in step.items() if k != "__mean__"}
            vals = [x.get(col) for x in cur if isinstance(x, dict) and all(x.get(k) == v for k, v in match.items())]
            if not vals or any(not isinstance(v, (int, float)) or isinstance(v, bool) for v in vals):
                raise ReportError(f"{where}: no numeric {col!r} in the rows matching {match} (path {path})")
            cur = sum(vals) / len(vals)
        elif isinstance(step, dict) and isinstance(cur, list):
            hits = [x for x in cur if isinstance(x, dict) and all(x.get(k) == v for k, v in step.items())]
            if len(hits) != 1:
                raise ReportError(f"{where}: {len(hits)} elements match {step} (path {path})")
            cur = hits[0]
        elif isinstance(step, int) and isinstance(cur, list) and -len(cur) <= step < len(cur):
            cur = cur[step]
        elif isinstance(step, str) and isinstance(cur, dict) and step in cur:
            cur = cur[step]
        else:
            raise ReportError(f"{where}: missing key {step!r} (path {path})")
    return cur


def _read_json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except json.JSONDecodeError as e:
        raise ReportError(f"{path}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None


def _git(*args):
    try:
        r = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10)
        return r.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def _iso(t: float) -> str:
    return _dt.datetime.fromtimestamp(t, _dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _command(argv) -> str:
    """``python -m MODULE ARGS`` from a driver's ``sys.argv`` (argv[0] = the module's file), ``--out`` as OUT."""
    mod = argv[0]
    rel = os.path.relpath(os.path.abspath(mod), ROOT) if mod.endswith(".py") else mod
    if rel.endswith(".py") and not rel.startswith(".."):
        mod = rel[:-3].replace(os.sep, ".")
    elif mod.endswith(".py") and os.path.basename(os.path.dirname(mod)) == "experiments":  # another checkout
        mod = "experiments." + os.path.basename(mod)[:-3]
    args = list(argv[1:])
    for i, a in enumerate(args[:-1]):
        if a == "--out":
            args[i + 1] = "OUT"
    return " ".join(["python", "-m", mod, *args])


def _engine_provenance(rec: dict, date, wall_s) -> dict:
    """The provenance of a sweep engine's record (an invocation of sweep.json, a point.json)."""
    p = rec.get("provenance", {})
    keys = ("git_commit", "git_dirty", "host")
    return {**{k: p.get(k) for k in keys}, "date": date, "versions": p.get("versions"), "wall_s": wall_s}


def _engine_command(rec: dict):
    """The command line a sweep engine's record ran, or None."""
    p = rec.get("provenance", {})
    return _command(p["argv"]) if p.get("argv") else None


def _provenance(run_dir: str, summary_path: str) -> tuple:
    """(provenance, command or None) of a run folder: point.json, provenance.json, else the file's time."""
    point, prov_file = os.path.join(run_dir, "point.json"), os.path.join(run_dir, "provenance.json")
    sweep = os.path.join(run_dir, "sweep.json")
    if os.path.isfile(sweep) and not os.path.isfile(point):  # a sweep's folder: its last invocation
        runs = _read_json(sweep).get("invocations") or []
        if not runs:
            raise ReportError(f"{sweep}: missing key 'invocations'")
        inv = runs[-1]
        if inv.get("n_failed"):
            raise ReportError(f"{sweep}: key 'invocations[-1].n_failed' is {inv['n_failed']}: some points failed")
        prov = _engine_provenance(inv, inv.get("started"), inv.get("wall_s"))
        prov.update(executor=inv.get("executor"), workers=inv.get("n_workers"))
        return prov, _engine_command(inv)
    if os.path.isfile(point):
        rec = _read_json(point)
        if rec.get("status") != "ok":
            raise ReportError(f"{point}: key 'status' is {rec.get('status')!r}: the point did not finish")
        return _engine_provenance(rec, rec.get("ended"), rec.get("run_s")), _engine_command(rec)
    if os.path.isfile(prov_file):
        p = _read_json(prov_file)
        if p.get("exit_status", 0) != 0:
            raise ReportError(f"{prov_file}: key 'exit_status' is {p['exit_status']}: the run did not finish")
        prov = {
            k: p.get(k)
            for k in ("git_commit", "git_dirty", "dirty_files", "host", "machine", "wall_s", "load_average_end")
        }
        prov["date"] = p.get("ended") or p.get("date")
        return prov, _command(p["argv"]) if p.get("argv") else p.get("command")
    mtime = os.path.getmtime(summary_path)
    before = _git("log", "-1", f"--before={_iso(mtime)}", "--format=%H")
    return (
        {
            "git_commit": before,
            "git_dirty": None,
            "date": _iso(mtime),
            "commit_note": "the run folder holds no provenance: the last commit before summary.json was "
            "written; the working tree may have differed",
        },
        None,
    )


def _config_facts(run_dir: str) -> dict:
    path = os.path.join(run_dir, "config.resolved.yaml")
    if not os.path.isfile(path):
        return {}
    with open(path) as f:
        cfg = yaml.safe_load(f) or {}
    out = {}

    def walk(d, prefix):
        for k, v in d.items():
            if k == "targets":
                out[prefix + k] = v
            elif isinstance(v, dict):
                walk(v, f"{prefix}{k}.")
            elif v is None or isinstance(v, (bool, int, float, str)) or (isinstance(v, list) and len(v) <= 20):
                out[prefix + k] = v

    walk(cfg, "")
    return out


def _points(run_dir: str, columns=None):
    """A sweep's table (timing columns left out; with ``columns`` only those, the point id, seed and status)."""
    path = os.path.join(run_dir, "points.csv")
    if not os.path.isfile(path):
        return None
    from sensorcal_jax.runs.store import TIMING

    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if columns is not None:
        want = {"point", "seed", "seed_index", "status", *columns}
        keep = want.__contains__
    else:
        keep = lambda k: k != "error" and not TIMING.search(k)
    return [{k: _number(v) for k, v in r.items() if keep(k)} for r in rows]


def _number(s):
    if s in ("", None):
        return None
    for conv in (int, float):
        try:
            return conv(s)
        except ValueError:
            pass
    return {"True": True, "False": False}.get(s, s)


def load_catalog(path: str = CATALOG) -> dict:
    cat = _read_json(path)
    if not isinstance(cat, dict):
        raise ReportError(f"{path}: the top level must map experiment names to entries")
    return cat


def build_rows(spec: dict, summary: dict, where: str) -> list:
    """Rows of a collected run: the catalog's ``rows`` (path into the summary), then each remaining check."""
    rows, used = [], set()
    checks = summary.get("checks") or {}
    for i, r in enumerate(spec.get("rows", [])):
        if "check" in r:
            if r["check"] not in checks:
                raise ReportError(f"{where}: missing key 'checks.{r['check']}' (catalog rows[{i}])")
            c = checks[r["check"]]
            used.add(r["check"])
            rows.append(
                {
                    "quantity": r.get("quantity", r["check"]),
                    "thesis": r.get("thesis"),
                    "ours": c["value"],
                    "target": c["target"],
                    "pass": bool(c["pass"]),
                    "check": r["check"],
                    "note": c.get("reading", r.get("note")),
                }
            )
        else:
            rows.append(
                {
                    "quantity": r["quantity"],
                    "thesis": r.get("thesis"),
                    "ours": lookup(summary, r["path"], where),
                    "target": None,
                    "pass": None,
                    "note": r.get("note"),
                }
            )
    for name in sorted(set(checks) - used):
        c = checks[name]
        rows.append(
            {
                "quantity": name,
                "thesis": None,
                "ours": c["value"],
                "target": c["target"],
                "pass": bool(c["pass"]),
                "check": name,
                "note": c.get("reading"),
            }
        )
    return [{k: v for k, v in r.items() if v is not None or k in ("ours", "pass")} for r in rows]


def collect(run_dir: str, name: str, catalog: dict | None = None, command: str | None = None) -> dict:
    """Condense a run folder into a results file's content (validated)."""
    summary_path = os.path.join(run_dir, "summary.json")
    catalog = load_catalog() if catalog is None else catalog
    if name not in catalog:
        raise ReportError(f"{CATALOG}: no entry {name!r} (add the thesis' numbers and rows for it first)")
    spec = catalog[name]
    points = _points(run_dir, spec.get("point_columns"))
    if os.path.isfile(summary_path):
        summary = _read_json(summary_path)
    elif points is not None:
        sweep = os.path.join(run_dir, "sweep.json")
        if not os.path.isfile(sweep):
            raise ReportError(f"{run_dir}: points.csv without sweep.json: the sweep has not finished")
        n = (_read_json(sweep).get("invocations") or [{}])[-1].get("n_points")
        bad = [p.get("point") for p in points if p.get("status") != "ok"]
        if n != len(points) or bad:
            raise ReportError(
                f"{os.path.join(run_dir, 'points.csv')}: {len(points)} rows for {n} points"
                + (f", not ok: {bad[:3]}" if bad else "")
            )
        summary = {"points": points}
    else:
        raise ReportError(f"{run_dir}: no summary.json (nor a sweep's points.csv) in the run folder")
    prov, cmd = _provenance(
        run_dir, summary_path if os.path.isfile(summary_path) else os.path.join(run_dir, "points.csv")
    )
    cmd = command or cmd or spec.get("command")
    if not cmd:
        raise ReportError(f"{run_dir}: no command recorded; pass --command")
    cmd = cmd.replace(os.path.abspath(run_dir), "OUT")
    if spec.get("machine") and not prov.get("machine"):
        prov["machine"] = spec["machine"]
    if spec.get("commit_note") and not prov.get("git_commit"):
        prov["commit_note"] = spec["commit_note"]
    prov = {k: v for k, v in prov.items() if v is not None or k == "git_commit"}
    where = f"{summary_path} (entry {name!r})"
    out = {
        "name": name,
        "source": "regenerated",
        "command": cmd,
        "provenance": prov,
        "rows": build_rows(spec, summary, where),
        "checks": summary.get("checks") or {},
        "summary": condense(summary),
        "config_facts": _config_facts(run_dir),
    }
    for key in spec.get("keep", ()):  # parts condense() drops that the catalog's rows read
        out["summary"][key] = lookup(summary, [key], where)
    if points is not None:
        out["points"] = points
    for key in ("chapter", "order", "reproduces", "title", "config", "figure", "evidence"):
        if key in spec:
            out[key] = spec[key]
    return validate(out, f"{run_dir} -> {name}.json")


def write_json(path: str, obj) -> None:
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1, sort_keys=True, allow_nan=True)
        f.write("\n")
    os.replace(tmp, path)
