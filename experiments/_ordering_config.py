"""The config of ``experiments.ordering``, declared once (sensorcal_jax.runs.settings): defaults, checks and
docs/configs.md's table, one builder per section; ``resolve_config`` reads a raw config with it."""

from __future__ import annotations

import functools
from dataclasses import dataclass

from sensorcal_jax.runs.config import ConfigError, merge_defaults
from sensorcal_jax.runs.settings import is_int

_METHODS = ("greedy", "threshold", "exact", "nico", "greedy_prune", "min_cover")
_SWEEPABLE = ("data.n_edges", "data.n_agents", "data.n_observations", "inference.n_agents")


def _methods_ok(m) -> bool:
    return isinstance(m, list) and bool(m) and all(x in _METHODS for x in m) and len(set(m)) == len(m)


def _n_agents_ok(n) -> bool:
    return n is True or is_int(n, 1)


def _data_section():
    """The ``Data`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class Data:
        """The detections: a simulated network (its keys, checked when there is no file) or ``file``."""

        file: str | None = setting(
            None, "an events / order file instead of the simulator (trials 1, no sweep)", kind="str", want="a path"
        )
        allow_case_variants: bool = setting(
            False, "data.file: labels that differ only in case (CAM-1, cam-1) are two sensors (false: an error)"
        )
        n_nodes: int = setting(10, "simulator: nodes (>= 2)")
        n_edges: int = setting(12, "simulator: directed edges (>= 1)")
        n_agents: int = setting(4, "simulator: agents (>= 1)")
        n_observations: int = setting(10000, "simulator: detections (>= 2)")
        speed: float = setting(1.0, "simulator: agents' speed")
        area: float = setting(100.0, "simulator: side of the square")

    return Data


def _inference_section():
    """The ``Inference`` section."""
    from sensorcal_jax.runs.settings import Check, setting

    @dataclass(frozen=True)
    class Inference:
        """The ordering solvers (topology.ordering) and the search over the number of agents."""

        methods: list = setting(
            ["greedy"],
            f"solvers run on the same data: {' | '.join(_METHODS)}",
            check=Check(fn=_methods_ok, want=f"a non-empty list of distinct names from {list(_METHODS)}"),
        )
        n_agents: int | None = setting(
            None,
            "agents; null: searched up to n_max; true: the simulator's",
            check=Check(fn=_n_agents_ok, want="null (search), true (the simulator's) or an integer >= 1"),
        )
        n_max: int = setting(10, "the most agents the search tries", min=1)
        tol: int = setting(0, "the search's tolerance (unexplained detections)", min=0)
        rule: str = setting(
            "stop", "the search's rule", check=Check(choices=("stop", "knee"), want="'stop' (the thesis') or 'knee'")
        )
        full_curve: bool = setting(True, "the whole N curve, not only up to the stop")
        self_loops: bool = setting(False, "allow an edge from a sensor to itself")
        mu_reading: str = setting(
            "derived",
            "the thesis' mu read as printed or derived",
            check=Check(choices=("printed", "derived"), want="'printed' or 'derived'"),
        )
        cover_time_limit: float = setting(
            10.0, "min_cover: seconds the integer program may take per N before the best cover found is kept", min=0.001
        )

    return Inference


def _needed_section():
    """The ``Needed`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class Needed:
        """Observations needed: the fewest n_observations of the sweep at which the Hamming error falls to this."""

        hamming_max: int | None = setting(None, "Hamming error reached (needs sweep.data.n_observations)")

    return Needed


def _warmstart_section():
    """The ``WarmStart`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class WarmStart:
        """The Ch.8 §2 warm start: Ch.3 configs run twice, from the uniform start and from the ordering estimate."""

        level_one_config: str | None = setting(
            None, "a configs/topology YAML for Level One", kind="str", want="a path to a configs/topology YAML"
        )
        level_one_trials: int | None = setting(None, "its trials; null: the config's", kind="int", min=1)
        level_two_config: str | None = setting(
            None, "a configs/topology YAML for Level Two", kind="str", want="a path to a configs/topology YAML"
        )
        level_two_trials: int = setting(1, "its trials", min=1)

    return WarmStart


def _bench_section():
    """The ``Bench`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class Bench:
        """Solver wall time on one long simulated sequence (topology.ordering_bench); null n_observations: none."""

        n_observations: int | None = setting(None, "detections of the bench sequence; null: no bench")
        n_nodes: int = setting(20, "bench: nodes")
        n_edges: int = setting(40, "bench: edges")
        n_agents: int = setting(4, "bench: agents")
        methods: list = setting(["greedy", "threshold", "nico"], "bench: solvers timed")
        repeats: int = setting(3, "bench: repeats (best of)")
        greedy_max_s: float | None = setting(None, "check: greedy's best wall time < this (seconds)")

    return Bench


def _output_section():
    """The ``Output`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class Output:
        """What the run writes besides the summary."""

        plots: bool = setting(True, "write the PNG figures (--no-plots: false)")
        x: str | None = setting(None, "sweep.png's x axis: a sweep key (default data.n_observations, else the last)")
        fix: dict | None = setting(None, "{sweep key: value}: the cells drawn; one panel per value of the other key")

    return Output


@functools.cache
def settings():
    """The config of ``experiments.ordering``, declared once (docs/configs.md's table comes from it)."""
    from sensorcal_jax.runs.settings import section, setting

    Data, Inference, Needed, WarmStart, Bench, Output = (
        _data_section(),
        _inference_section(),
        _needed_section(),
        _warmstart_section(),
        _bench_section(),
        _output_section(),
    )

    @dataclass(frozen=True)
    class Config:
        """``python -m experiments.ordering CONFIG.yaml``."""

        name: str | None = setting(None, "the run's name; null: the config file's name", kind="str")
        seed: int = setting(0, "the random seed", min=0)
        trials: int = setting(1, "simulated sequences per cell", min=1)
        data: Data = section(Data, "the detections")
        inference: Inference = section(Inference, "the solvers")
        sweep: dict = section(
            dict, f"{{key: [values]}}, at most two of {list(_SWEEPABLE)}: one cell per combination", open=True
        )
        needed: Needed = section(Needed, "observations needed")
        targets: list = setting(
            [],
            "each {method, metric (mean_hamming | needed_mean), cell: {key: value}, max} or {method, metric, "
            "less: cell, than: cell} (the first cell's metric below the second's)",
        )
        warm_start: WarmStart = section(WarmStart, "the warm start")
        bench: Bench = section(Bench, "the solver bench")
        output: Output = section(Output, "what is written")

    return Config


def _defaults():
    from sensorcal_jax.runs.settings import defaults

    return defaults(settings())


def resolve_config(raw: dict) -> dict:
    from sensorcal_jax.runs.settings import validate

    cfg = merge_defaults(raw, _defaults())
    cfg["sweep"].pop("__open__", None)
    d, inf = cfg["data"], cfg["inference"]
    given = raw.get("data") or {}
    if d["file"] is not None:
        extra = [k for k in given if k not in ("file", "allow_case_variants")]
        if extra:
            raise ConfigError(f"config: data.file given together with simulator keys {extra}; use one or the other")
        if cfg["trials"] != 1:
            raise ConfigError("config: trials must be 1 when data.file names one network")
        if cfg["sweep"]:
            raise ConfigError("config: sweep needs the simulator (data.file names one network)")
        if inf["n_agents"] is True:
            raise ConfigError("config: inference.n_agents: true needs the simulator (a file has no true N)")
    for k, lo in (("n_nodes", 2), ("n_edges", 1), ("n_agents", 1), ("n_observations", 2)):
        if d["file"] is None and not is_int(d[k], lo):
            raise ConfigError(f"config: data.{k} must be an integer >= {lo}, got {d[k]!r}")
    validate(cfg, settings())
    m = inf["methods"]
    sw = cfg["sweep"]
    if len(sw) > 2:
        raise ConfigError(f"config: sweep takes at most two keys, got {list(sw)}")
    for k, vals in sw.items():
        if k not in _SWEEPABLE:
            raise ConfigError(f"config: sweep.{k}: unknown key (sweepable: {list(_SWEEPABLE)})")
        lo = 2 if k == "data.n_observations" else 1
        if (
            not isinstance(vals, list)
            or not vals
            or not all(is_int(v, lo) for v in vals)
            or len(set(vals)) != len(vals)
        ):
            raise ConfigError(f"config: sweep.{k} must be a non-empty list of distinct integers >= {lo}, got {vals!r}")
    h = cfg["needed"]["hamming_max"]
    if h is not None and ("data.n_observations" not in sw or not is_int(h, 0)):
        raise ConfigError("config: needed.hamming_max must be an integer >= 0 and needs sweep.data.n_observations")
    ws = cfg["warm_start"]
    if (ws["level_one_config"] or ws["level_two_config"]) and (cfg["sweep"] or d["file"] is not None):
        raise ConfigError("config: warm_start runs the Ch.3 configs' own data; no sweep or data.file with it")
    b = cfg["bench"]
    if b["n_observations"] is not None:
        for k, lo in (("n_observations", 2), ("n_nodes", 2), ("n_edges", 1), ("n_agents", 1), ("repeats", 1)):
            if not is_int(b[k], lo):
                raise ConfigError(f"config: bench.{k} must be an integer >= {lo}, got {b[k]!r}")
        if not isinstance(b["methods"], list) or any(x not in _METHODS for x in b["methods"]):
            raise ConfigError(f"config: bench.methods must be a list of names from {list(_METHODS)}")
    o = cfg["output"]
    if o["x"] is not None and o["x"] not in sw:
        raise ConfigError(f"config: output.x must be one of the sweep keys {list(sw)}, got {o['x']!r}")
    if o["fix"] is not None and (
        not isinstance(o["fix"], dict) or any(k not in sw or v not in sw[k] for k, v in o["fix"].items())
    ):
        raise ConfigError(f"config: output.fix must map sweep keys to swept values, got {o['fix']!r}")
    if not isinstance(cfg["targets"], list):
        raise ConfigError(f"config: targets must be a list, got {cfg['targets']!r}")
    for i, t in enumerate(cfg["targets"]):
        ok = isinstance(t, dict) and t.get("method") in m and t.get("metric") in ("mean_hamming", "needed_mean")
        ok = ok and (set(t) == {"method", "metric", "cell", "max"} or set(t) == {"method", "metric", "less", "than"})
        if not ok:
            raise ConfigError(
                f"config: targets[{i}] must be {{method (one of inference.methods), metric "
                f"(mean_hamming | needed_mean), cell, max}} or {{method, metric, less, than}}, got {t!r}"
            )
    return cfg
