"""Read a run folder back, so a notebook looks at a run without running its sampler again.

    import sensorcal_jax as sc
    run = sc.load_run("runs/pslp-quick")  # what `python -m experiments.pslp configs/pslp/quick.yaml` wrote
    run.kind, run.config, run.summary   # "pslp", config.resolved.yaml, summary.json
    run.idata                           # ArviZ InferenceData of posterior.nc (pslp and robot runs)
    run.result.az_summary()             # az.summary of the free sensors' positions (R-hat, ESS)
    run.plot(level=0.9)                 # posterior clouds with 90% credible ellipses, the truth
    sweep = sc.load_run("runs/sweep")   # points.csv and one folder per point (docs/sweeps.md)
    sweep.table; sweep.run(0); sweep.plot("mean_error")

What a folder holds is read from its files: ``points.csv`` is a sweep (:class:`Sweep`); otherwise the
driver's ``config.resolved.yaml`` says which driver wrote it (pslp, robot, topology, ordering, exploration;
any other driver's folder is kind ``"run"``) and the kind's files must be there (:data:`FILES`);
without the config the files decide.  :class:`Run` holds the config, the summary, the InferenceData and
``result``: a :class:`PosteriorCloud` (pslp, robot), ``TopologyResult.load(path)`` (topology), an
``OrderingResult`` rebuilt from ``topology.json`` (ordering) or None.  A folder that is not a run, a
missing file or a file that does not parse raises :class:`RunError` naming the path and what is missing.
"""

from __future__ import annotations

import json
import math
import os
from types import SimpleNamespace

import numpy as np
import yaml

from ..figstyle import legend_right
from ..posterior_cloud import PosteriorCloud, ellipse_axes

__all__ = ["load_run", "Run", "Sweep", "PosteriorCloud", "RunError", "FILES", "ellipse_axes"]

# the files each kind of run folder must hold (ordering: topology.json too unless a bench / warm-start run;
# exploration: hypotheses.json too for experiment: single)
FILES = {
    "pslp": ("config.resolved.yaml", "summary.json", "posterior.nc"),
    "robot": ("config.resolved.yaml", "summary.json", "posterior.nc"),
    "topology": ("config.resolved.yaml", "summary.json", "topology.json", "result.npz"),
    "ordering": ("config.resolved.yaml", "summary.json"),
    "exploration": ("config.resolved.yaml", "summary.json"),
    "run": ("config.resolved.yaml", "summary.json"),
}
DRIVER = {
    "pslp": "experiments.pslp",
    "robot": "experiments.robot",
    "topology": "experiments.topology",
    "ordering": "experiments.ordering",
    "exploration": "experiments.exploration",
    "run": "an experiments driver",
}


class RunError(ValueError):
    """A folder that is not a run, or a run file that is missing or does not parse (the message names it)."""


def load_run(path):
    """The :class:`Run` (or :class:`Sweep`, for a folder with ``points.csv``) stored in the folder ``path``."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise RunError(f"{path}: no such folder")
    if not os.path.isdir(path):
        raise RunError(f"{path}: is a file; load_run takes the run folder (what a driver's --out names)")
    has = lambda name: os.path.isfile(os.path.join(path, name))
    if has("points.csv"):
        return Sweep(path)
    known = ("config.resolved.yaml", "summary.json", "posterior.nc", "topology.json", "hypotheses.json", "point.json")
    if not any(has(n) for n in known):
        raise RunError(
            f"{path}: not a run folder (none of config.resolved.yaml, summary.json, points.csv in it; "
            "a run folder is what `python -m experiments.<driver> CONFIG --out DIR` writes)"
        )
    point = _read_json(os.path.join(path, "point.json")) if has("point.json") else None
    if point is not None and point.get("status") == "failed":
        raise RunError(f"{path}: this sweep point failed, nothing to load: {point.get('error')}")
    config = _read_yaml(os.path.join(path, "config.resolved.yaml")) if has("config.resolved.yaml") else None
    kind = _kind_of_config(config) if config is not None else _kind_of_files(has)
    missing = [n for n in FILES[kind] if not has(n)]
    if missing:
        raise RunError(
            f"{path}: {' and '.join(missing)} missing: a {kind} run folder ({DRIVER[kind]}) holds "
            f"{', '.join(FILES[kind])} (an unfinished run writes its summary last)"
        )
    run = Run(path, kind, config, _read_json(os.path.join(path, "summary.json")), point)
    if has("posterior.nc"):
        _ = run.idata  # read now: a corrupt file or the wrong driver's posterior surfaces here, named
    return run


def _kind_of_config(cfg: dict) -> str:
    alg, inf = cfg.get("algorithm"), cfg.get("inference")
    if "experiment" in cfg and "world" in cfg:
        return "exploration"
    if isinstance(inf, dict) and "methods" in inf:
        return "ordering"
    if isinstance(inf, dict) and "ln_ssl" in inf:
        return "topology"
    if isinstance(alg, dict) and "sensors_per_iteration" in alg:
        return "pslp"
    if "baselines" in cfg and "hausdorff" in cfg:
        return "robot"
    return "run"


def _kind_of_files(has) -> str:
    for name, kind in (
        ("result.npz", "topology"),
        ("topology.json", "ordering"),
        ("hypotheses.json", "exploration"),
        ("posterior.nc", "pslp"),
    ):
        if has(name):
            return kind
    return "run"


def _read_json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except json.JSONDecodeError as e:
        raise RunError(f"{path}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None
    except OSError as e:
        raise RunError(f"{path}: cannot be read ({e.strerror})") from None


def _read_yaml(path):

    try:
        with open(path) as f:
            cfg = yaml.safe_load(f)
    except yaml.YAMLError as e:
        raise RunError(f"{path}: not valid YAML ({e})".replace("\n", " ")) from None
    except OSError as e:
        raise RunError(f"{path}: cannot be read ({e.strerror})") from None
    if not isinstance(cfg, dict):
        raise RunError(f"{path}: a resolved config is a mapping, got {type(cfg).__name__}")
    return cfg


class Run:
    """One run folder: ``kind``, ``config`` (config.resolved.yaml), ``summary`` (summary.json), ``point``
    (point.json in a sweep, else None), ``files``, ``figures`` (the PNGs), ``idata`` (posterior.nc, or None),
    ``record`` (topology.json / hypotheses.json, or None), ``result`` (see the module docstring), ``plot()``."""

    def __init__(self, path, kind, config, summary, point=None):
        self.path, self.kind, self.config, self.summary, self.point = path, kind, config, summary, point
        self._cache = {}

    def __repr__(self) -> str:
        extra = f", point {self.point.get('overrides')} seed {self.point.get('seed')}" if self.point else ""
        return f"Run({self.kind}, {self.path!r}{extra}, files: {', '.join(self.files)})"

    def _file(self, name):
        return os.path.join(self.path, name)

    @property
    def files(self) -> list:
        return sorted(os.listdir(self.path))

    @property
    def figures(self) -> list:
        return [self._file(n) for n in self.files if n.endswith(".png")]

    def _cached(self, key, make):
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    @property
    def idata(self):
        """posterior.nc as ArviZ InferenceData (read into memory once), or None when the run wrote none."""
        return self._cached("idata", self._read_idata)

    def _read_idata(self):
        f = self._file("posterior.nc")
        if not os.path.isfile(f):
            return None
        import arviz as az  # deferred: arviz (and xarray) only when a posterior is read

        try:
            idata = az.from_netcdf(f)
            for g in idata.groups():
                getattr(idata, g).load()
        except Exception as e:  # h5py / xarray errors of a truncated or foreign file
            raise RunError(f"{f}: cannot be read as ArviZ netCDF ({type(e).__name__}: {e})") from None
        want = {"pslp": "position", "robot": "sensor"}.get(self.kind)
        if want is not None and ("posterior" not in idata.groups() or want not in idata.posterior):
            raise RunError(f"{f}: no posterior.{want} (a {self.kind} run's posterior.nc has one)")
        return idata

    @property
    def record(self):
        """topology.json (topology, ordering) or hypotheses.json (exploration) as a dict; None without one."""
        for name in ("topology.json", "hypotheses.json"):
            if os.path.isfile(self._file(name)):
                return self._cached(name, lambda name=name: _read_json(self._file(name)))
        return None

    @property
    def result(self):
        return self._cached("result", self._make_result)

    def _make_result(self):
        if self.kind in ("pslp", "robot"):
            return PosteriorCloud.from_run(self)
        if self.kind == "topology":
            from ..topology.result import (
                TopologyResult,
            )  # deferred: topology.result imports JAX; reading a pslp or robot run does not need it

            try:
                return TopologyResult.load(self.path)
            except (KeyError, OSError, ValueError) as e:
                raise RunError(f"{self._file('result.npz')}: cannot be read as a TopologyResult ({e})") from None
        if self.kind == "ordering" and self.record is not None:
            return _ordering_result(self.record, self._file("topology.json"))
        return None

    @property
    def true_adjacency(self):
        """(M, M) bool adjacency of the true graph in topology.json's sensor order (None when not known)."""
        rec = self.record if self.kind in ("topology", "ordering") else None
        if rec is None or rec.get("true_edges") is None:
            return None
        idx = {s: i for i, s in enumerate(rec["sensors"])}
        adj = np.zeros((len(idx), len(idx)), bool)
        for a, b in rec["true_edges"]:
            adj[idx[a], idx[b]] = True
        return adj

    def plot(self, **kw):
        """pslp / robot: the posterior clouds (:meth:`PosteriorCloud.plot`); topology / ordering: the inferred
        graph over the truth (the result's own ``plot``: red dotted = not a true edge, grey dashed = missed)."""
        res = self.result
        if self.kind in ("pslp", "robot"):
            return res.plot(**kw)
        if self.kind in ("topology", "ordering") and res is not None:
            adj = self.true_adjacency
            if self.kind == "topology" and adj is not None:
                m = adj.astype(float)
                adj = SimpleNamespace(transition_matrix=lambda: m)  # what TopologyResult.plot reads of a graph
            return res.plot(true_graph=adj, **kw)
        raise RunError(f"{self.path}: a {self.kind} run has no plot here; its figures: {self.figures}")


def _ordering_result(rec: dict, where: str):
    """An OrderingResult from its ``topology.json`` (``n_lists`` is not stored there: None)."""
    from ..topology.ordering.result import (
        OrderingResult,
    )  # deferred: topology.ordering imports JAX through topology; only ordering runs need it

    try:
        labels = tuple(rec["sensors"])
        idx = {s: i for i, s in enumerate(labels)}
        V = len(labels)
        adj = np.zeros((V, V), bool)
        for a, b in rec["edges"]:
            adj[idx[a], idx[b]] = True
        order = rec.get("greedy_order")
        return OrderingResult(
            labels=labels,
            n_agents=rec["n_agents"],
            method=rec["method"],
            adjacency=adj,
            tally=np.asarray(rec["tally_matrix"], int),
            threshold=rec["threshold"],
            greedy_order=None if order is None else np.array([idx[a] * V + idx[b] for a, b in order], int),
            greedy_gains=None if order is None else np.asarray(rec["greedy_gains"], int),
            n_observations=rec["n_observations"],
            n_windows=rec["n_windows"],
            n_empty=rec["n_empty_windows"],
            n_lists=None,
            self_loops=rec["self_loops"],
            searched=rec["n_agents_searched"],
            search_stopped=rec["search_stopped"],
            curve=rec["n_curve"],
            wall_time_s=rec["runtime_s"],
        )
    except (KeyError, TypeError, ValueError) as e:
        raise RunError(f"{where}: not an ordering topology.json ({type(e).__name__}: {e})") from None


class Sweep:
    """A sweep's run store: ``table`` (points.csv as a pandas DataFrame), ``swept`` (the swept keys),
    ``invocations`` (sweep.json), ``run(i or point id)`` (that point's :class:`Run`, loaded on first use),
    ``runs()``, ``plot(metric, x)`` (mean and sd over the seeds against a swept key)."""

    kind = "sweep"

    def __init__(self, path):
        import pandas as pd  # deferred: pandas only when a sweep table is read

        self.path = path
        f = os.path.join(path, "points.csv")
        try:
            self.table = pd.read_csv(f)
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
            raise RunError(f"{f}: cannot be read as a points table ({type(e).__name__}: {e})") from None
        cols = list(self.table.columns)
        if "point" not in cols or "seed" not in cols or cols.index("seed") < cols.index("point"):
            raise RunError(
                f"{f}: not a sweep's points table (columns point, the swept keys, seed, ... expected; got {cols[:6]})"
            )
        self.swept = cols[cols.index("point") + 1 : cols.index("seed")]
        sj = os.path.join(path, "sweep.json")
        self.invocations = _read_json(sj) if os.path.isfile(sj) else []
        self._runs = {}

    def __len__(self) -> int:
        return len(self.table)

    @property
    def metrics(self) -> list:
        """The numeric columns of the points' summaries (after ``status``), timing columns left out."""
        from pandas.api.types import is_numeric_dtype  # deferred: pandas only when a sweep table is read

        cols = list(self.table.columns)
        start = cols.index("status") + 1 if "status" in cols else cols.index("seed") + 1
        timing = lambda c: "time" in c or c.endswith("_s") or "_s_" in c
        return [c for c in cols[start:] if c != "error" and not timing(c) and is_numeric_dtype(self.table[c])]

    def __repr__(self) -> str:
        ok = int((self.table["status"] == "ok").sum()) if "status" in self.table else len(self)
        return f"Sweep({self.path!r}: {len(self)} points ({ok} ok), swept {self.swept})"

    def run(self, which) -> Run:
        """Point ``which`` (a row number of ``table`` or a point id) as a :class:`Run`."""
        ids = list(self.table["point"])
        if isinstance(which, (int, np.integer)):
            if not -len(ids) <= which < len(ids):
                raise IndexError(f"{self.path}: {len(ids)} points, no row {which}")
            which = ids[which]
        if which not in ids:
            raise RunError(f"{self.path}: no point {which!r} in points.csv")
        if which not in self._runs:
            self._runs[which] = load_run(os.path.join(self.path, which))
        return self._runs[which]

    def runs(self):
        """The points whose status is ok, one :class:`Run` at a time."""
        for i, st in enumerate(self.table.get("status", ["ok"] * len(self))):
            if st == "ok":
                yield self.run(i)

    def plot(self, metric: str, x: str | None = None, ax=None):
        """``metric`` (a points.csv column) against the swept key ``x`` (default the first): mean and one sd over
        the seeds of the ok points, one line per value of the other swept keys; the legend right of the axes."""
        import matplotlib.pyplot as plt  # deferred: pyplot only when something is drawn
        from pandas.api.types import is_numeric_dtype  # deferred: pandas only when a sweep table is read

        t = self.table[self.table["status"] == "ok"] if "status" in self.table else self.table
        x = x or (self.swept[0] if self.swept else "seed")
        for name in (metric, x):
            if name not in t:
                raise RunError(f"{self.path}/points.csv: no column {name!r} (columns: {list(t.columns)})")
        if ax is None:
            _, ax = plt.subplots(figsize=(5.5, 3.8))
        col = t[x]
        numeric = is_numeric_dtype(col) and col.dtype != bool and not col.isna().any()
        if numeric:
            t = t.assign(_x=col.to_numpy(float))
        else:  # text, true/false or a null among the values: one tick per value, in the sweep's order
            names = col.map(lambda v: "null" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v))
            levels = list(dict.fromkeys(names))
            t = t.assign(_x=names.map({v: i for i, v in enumerate(levels)}).to_numpy(float))
            ax.set_xticks(range(len(levels)), levels)
        others = [k for k in self.swept if k != x]
        groups = t.groupby(others, dropna=False) if others else [((), t)]
        for key, g in groups:
            s = g.groupby("_x")[metric].agg(["mean", "std"])
            key = key if isinstance(key, tuple) else (key,)
            label = ", ".join(f"{k}={v}" for k, v in zip(others, key)) or metric
            ax.errorbar(
                s.index.to_numpy(),
                s["mean"],
                yerr=s["std"].fillna(0.0),
                marker="o",
                capsize=3,
                label=f"{label}, +- 1 sd",
            )
        ax.set_xlabel(f"{x} (swept config key)")
        ax.set_ylabel(f"{metric} (points.csv column, mean over seeds)")
        ax.set_title(f"{metric} against {x}, {len(t)} points", fontsize=9)
        legend_right(ax)
        return ax
