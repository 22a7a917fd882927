"""The config of ``experiments.exploration``, declared once (sensorcal_jax.runs.settings): defaults, checks and
docs/configs.md's table, one builder per section; ``resolve_config`` reads a raw config with it."""

from __future__ import annotations

import functools
from dataclasses import dataclass

from sensorcal_jax.exploration.search import METHODS
from sensorcal_jax.runs.config import ConfigError, merge_defaults
from sensorcal_jax.runs.settings import is_int, is_number

EXPERIMENTS = ("single", "sweep", "dst_vs_beam", "doubling", "tree_growth", "cover_time")


def _world_section():
    """The ``World`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class World:
        """The world explored: a random planar graph (n_nodes, edge_ratio) or ``file``."""

        file: str | None = setting(None, "a world file (docs/formats.md; experiment single only)", kind="str")
        n_nodes: int = setting(10, "nodes of the random world (>= 2)")
        edge_ratio: float = setting(1.4, "edges per node of the random world (> 0)")

    return World


def _strategy_section():
    """The ``Strategy`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class Strategy:
        """The exploration strategy."""

        name: str = setting("lbe", "bft | bfet | lbe")
        p: float | None = setting(0.99, "lbe: the probability in (0, 1)")

    return Strategy


def _run_section(positive):
    """The ``Run`` section (``positive``: the positive-integer check)."""
    from sensorcal_jax.runs.settings import Check, setting

    @dataclass(frozen=True)
    class Run:
        """How long the agent walks."""

        until: str = setting(
            "coverage", "coverage | steps", check=Check(choices=("coverage", "steps"), want="'coverage' or 'steps'")
        )
        steps: int = setting(
            1000, "until steps: the walk's length", check=Check(kind="int", min=0, want="a non-negative integer")
        )
        max_steps: int = setting(200_000, "until coverage: the most steps", check=positive)

    return Run


def _search_section(positive):
    """The ``Search`` section (``positive``: the positive-integer check)."""
    from sensorcal_jax.runs.settings import Check, setting

    @dataclass(frozen=True)
    class Search:
        """The hypothesis search (exploration.search)."""

        method: str = setting(
            "beam", f"{' | '.join(METHODS)}", check=Check(choices=tuple(METHODS), want=f"one of {', '.join(METHODS)}")
        )
        n: int = setting(100, "beam width", check=positive)
        gamma: float = setting(1.05, "the weighted beam's gamma (>= 1)", check=Check(min=1, want="a number >= 1"))
        c: float = setting(2.0, "the weighted beam's c (>= 0)", check=Check(min=0, want="a number >= 0"))
        max_models: int | None = setting(
            200_000,
            "the most models kept",
            check=Check(kind="int", min=1, null=True, want="a positive integer or null"),
        )
        n_start: int = setting(1, "doubling: the first beam width", check=positive)
        n_max: int = setting(10_000, "doubling: the last beam width", check=positive)
        stop_at: int = setting(1000, "tree_growth: steps", check=positive)
        planar: bool = setting(False, "keep planar hypotheses only", null=False)

    return Search


def _sweep_section():
    """The ``Sweep`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class Sweep:
        """The driver's own sweep (the engine's grid / variants / seeds are docs/sweeps.md's)."""

        x: str = setting("edge_ratio", "the swept quantity: edge_ratio | n | n_nodes (by experiment)")
        values: list | None = setting(None, "its values")
        panels: list | None = setting(None, "experiment sweep: [{n_nodes, strategies, edge_ratio}] one panel each")
        strategies: list | None = setting(None, "doubling / tree_growth / cover_time: the strategies compared")

    return Sweep


def _output_section(positive):
    """The ``Output`` section (``positive``: the positive-integer check)."""
    from sensorcal_jax.runs.settings import Check, setting

    @dataclass(frozen=True)
    class Output:
        """What the run writes besides the summary."""

        plots: bool = setting(True, "write the PNG figures (--no-plots: false)")
        top_k: int = setting(3, "top models drawn", check=positive)
        max_hypotheses: int | None = setting(
            None,
            "the most hypotheses hypotheses.json keeps; null: all",
            check=Check(kind="int", min=0, want="a non-negative integer or null"),
        )
        plot_trial: int | str | None = setting(None, "the trial drawn: an index < trials or 'first_solved'; null: 0")

    return Output


def _targets_section():
    """The ``Targets`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class Targets:
        """The thesis' numbers checked (summary.json ``checks``)."""

        solved_min: float | list | None = setting(
            None, "single: fraction of trials solved >= this; sweep: a list of {n_nodes, x, min}"
        )
        weighted_ge_dst: bool | None = setting(None, "dst_vs_beam: the weighted beam solves at least what DST does")
        weighted_not_worse_p: float | None = setting(
            None, "dst_vs_beam: a level in (0, 1) of the one-sided exact McNemar test that weighted is not worse"
        )
        runtime_max_s: float | None = setting(None, "single: the slowest trial's runtime <= this (seconds)")
        not_reproduced: dict | None = setting(None, "{check name: the reading shown beside its FAIL}")

    return Targets


@functools.cache
def settings():
    """The config of ``experiments.exploration``, declared once (docs/configs.md's table comes from it); the checks
    that depend on the experiment (sweep, targets, output.plot_trial, strategies) are :func:`resolve_config`'s."""
    from sensorcal_jax.runs.settings import Check, section, setting

    positive = Check(kind="int", min=1, want="a positive integer")
    World, Strategy, Sweep, Targets = _world_section(), _strategy_section(), _sweep_section(), _targets_section()
    Run, Search, Output = _run_section(positive), _search_section(positive), _output_section(positive)

    @dataclass(frozen=True)
    class Config:
        """``python -m experiments.exploration CONFIG.yaml``."""

        name: str | None = setting(None, "the run's name; null: the config file's name", kind="str")
        seed: int = setting(0, "the random seed", null=False)
        trials: int = setting(1, "random worlds (or starts, with world.file)", check=positive)
        workers: int = setting(1, "worker processes for the trials", check=positive)
        experiment: str = setting(
            "single",
            " | ".join(EXPERIMENTS),
            check=Check(choices=EXPERIMENTS, want=f"one of {', '.join(EXPERIMENTS)}"),
        )
        world: World = section(World, "the world")
        strategy: Strategy = section(Strategy, "the strategy")
        run: Run = section(Run, "the walk")
        search: Search = section(Search, "the search")
        sweep: Sweep = section(Sweep, "the driver's sweep")
        output: Output = section(Output, "what is written")
        targets: Targets = section(Targets, "the checks")

    return Config


def _defaults():
    from sensorcal_jax.runs.settings import defaults

    return defaults(settings())


def _require(ok, msg):
    if not ok:
        raise ConfigError(f"config: {msg}")


def _strategy_spec(s, default_p, where):
    """Normalise a strategy entry (name or {name, p}) to a dict, validating it."""
    from sensorcal_jax.exploration import make_strategy

    if isinstance(s, str):
        s = {"name": s}
    _require(isinstance(s, dict), f"{where} must be a strategy name or {{name, p}}, got {s!r}")
    extra = set(s) - {"name", "p"}
    _require(not extra, f"unknown key(s) {sorted(extra)} in {where} (allowed: name, p)")
    name = s.get("name")
    spec = {"name": name.lower() if isinstance(name, str) else name}
    if spec["name"] == "lbe":
        spec["p"] = s.get("p", default_p)
    elif "p" in s:
        raise ConfigError(f"config: {where}: p applies to lbe only")
    try:
        make_strategy(spec["name"], spec.get("p"))
    except ValueError as e:
        raise ConfigError(f"config: {where}: {e}") from None
    return spec


def _resolve_world(cfg, given):
    w = cfg["world"]
    if w["file"] is None:
        _require(is_int(w["n_nodes"], 2), f"world.n_nodes must be an integer >= 2, got {w['n_nodes']!r}")
        _require(
            is_number(w["edge_ratio"]) and w["edge_ratio"] > 0,
            f"world.edge_ratio must be a positive number, got {w['edge_ratio']!r}",
        )
        return
    sim_keys = [k for k in given if k != "file"]
    _require(not sim_keys, f"world.file given together with generator keys {sim_keys}; use one or the other")
    _require(cfg["experiment"] == "single", "world.file works with experiment: single only")
    from sensorcal_jax.exploration import load_world

    try:
        load_world(w["file"])
    except ValueError as e:
        raise ConfigError(f"config: world.file: {e}") from None


def _resolve_panels(cfg):
    sw, w, p = cfg["sweep"], cfg["world"], cfg["strategy"].get("p") or 0.99
    _require(
        isinstance(sw["panels"], list) and sw["panels"],
        "sweep.panels must be a non-empty list of {n_nodes, strategies}",
    )
    panels = []
    for k, pnl in enumerate(sw["panels"]):
        _require(
            isinstance(pnl, dict) and not set(pnl) - {"n_nodes", "strategies", "edge_ratio"},
            f"sweep.panels[{k}] must be a mapping with keys n_nodes, strategies (and edge_ratio when sweep.x = n)",
        )
        n_nodes = pnl.get("n_nodes", w["n_nodes"])
        _require(is_int(n_nodes, 2), f"sweep.panels[{k}].n_nodes must be an integer >= 2")
        er = pnl.get("edge_ratio", w["edge_ratio"])
        _require(is_number(er) and er > 0, f"sweep.panels[{k}].edge_ratio must be a positive number")
        strs = pnl.get("strategies")
        _require(isinstance(strs, list) and strs, f"sweep.panels[{k}].strategies must be a non-empty list")
        panels.append(
            {
                "n_nodes": n_nodes,
                "edge_ratio": er,
                "strategies": [_strategy_spec(x, p, f"sweep.panels[{k}].strategies[{i}]") for i, x in enumerate(strs)],
            }
        )
    sw["panels"] = panels


def _resolve_sweep(cfg):
    sw, exp = cfg["sweep"], cfg["experiment"]
    allowed_x = {
        "sweep": ("edge_ratio", "n"),
        "dst_vs_beam": ("edge_ratio",),
        "doubling": ("edge_ratio",),
        "tree_growth": ("edge_ratio",),
        "cover_time": ("n_nodes",),
    }[exp]
    _require(
        sw["x"] in allowed_x, f"sweep.x must be one of {', '.join(allowed_x)} for experiment {exp}, got {sw['x']!r}"
    )
    if exp != "tree_growth":
        _require(isinstance(sw["values"], list) and sw["values"], "sweep.values must be a non-empty list")
        for v in sw["values"]:
            ok = is_int(v, 1) if sw["x"] in ("n", "n_nodes") else (is_number(v) and v > 0)
            _require(ok, f"sweep.values: bad value {v!r} for sweep.x = {sw['x']}")
    if exp == "sweep":
        _resolve_panels(cfg)
    elif exp in ("doubling", "tree_growth", "cover_time"):
        strs = sw["strategies"]
        _require(isinstance(strs, list) and strs, f"sweep.strategies must be a non-empty list for experiment {exp}")
        sw["strategies"] = [
            _strategy_spec(x, cfg["strategy"].get("p") or 0.99, f"sweep.strategies[{i}]") for i, x in enumerate(strs)
        ]


def _resolve_targets(cfg):
    t, exp = cfg["targets"], cfg["experiment"]
    sm = t["solved_min"]
    if sm is not None:
        if exp == "single":
            _require(
                is_number(sm) and 0 <= sm <= 1, "targets.solved_min must be a fraction in [0, 1] for experiment single"
            )
        elif exp == "sweep":
            _require(
                isinstance(sm, list) and all(isinstance(x, dict) and set(x) == {"n_nodes", "x", "min"} for x in sm),
                "targets.solved_min must be a list of {n_nodes, x, min} for a sweep",
            )
        else:
            raise ConfigError(f"config: targets.solved_min does not apply to experiment {exp}")
    a = t["weighted_not_worse_p"]
    if a is not None:
        _require(exp == "dst_vs_beam", "targets.weighted_not_worse_p applies to experiment dst_vs_beam only")
        _require(is_number(a) and 0 < a < 1, f"targets.weighted_not_worse_p must be a level in (0, 1), got {a!r}")
    nr = t["not_reproduced"]
    _require(
        nr is None or (isinstance(nr, dict) and all(isinstance(v, str) for v in nr.values())),
        "targets.not_reproduced must map check names to the reading (text)",
    )


def _resolve_output(cfg):
    o = cfg["output"]  # top_k, max_hypotheses: the declaration's checks
    if o["plot_trial"] is None:
        o["plot_trial"] = 0
    pt = o["plot_trial"]
    _require(
        pt == "first_solved" or (is_int(pt, 0) and pt < cfg["trials"]),
        f"output.plot_trial must be a trial index < trials or 'first_solved', got {pt!r}",
    )


def resolve_config(raw: dict) -> dict:
    from sensorcal_jax.runs.settings import validate

    cfg = merge_defaults(raw, _defaults())
    validate(cfg, settings())
    _resolve_world(cfg, raw.get("world") or {})
    st_raw = dict(cfg["strategy"])
    if "p" not in (raw.get("strategy") or {}) and st_raw.get("name") != "lbe":
        st_raw.pop("p", None)  # the default p belongs to LBE only
    cfg["strategy"] = _strategy_spec(st_raw, 0.99, "strategy")
    cfg["strategy"].setdefault("p", None)
    if cfg["experiment"] != "single":
        _resolve_sweep(cfg)
    _resolve_targets(cfg)
    _resolve_output(cfg)
    return cfg
