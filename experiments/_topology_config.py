"""The config of ``experiments.topology``, declared once (sensorcal_jax.runs.settings): defaults, checks and
docs/configs.md's table, one builder per section; ``resolve_config`` reads a raw config with it."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

from sensorcal_jax.io.events import DEFAULT_MIN_EVENTS
from sensorcal_jax.runs.config import ConfigError, merge_defaults
from sensorcal_jax.runs.settings import is_number
from sensorcal_jax.topology import MCEMSettings

_SIM_KEYS = (
    "n_nodes",
    "edge_ratio",
    "n_agents",
    "n_observations",
    "white_noise",
    "systematic_noise",
    "speed",
    "area",
    "systematic_factor",
)
_LEVEL_TWO_KEYS = ("beta", "gamma", "tau", "kappa", "lam", "per", "sensors_only", "batch")
_BASELINES = ("ellis", "mpz")


_MCEM_DOCS = {
    "K": "Level One: samples per chain per E-step (thesis default 20)",
    "family": "the delay distribution family of the MCEM model (topology.em.FAMILIES)",
    "n_chains": "sampler chains; the M-step pools their K x n_chains samples (two or more: R-hat of the edges)",
    "max_iter": "most EM iterations (the stopping rule: topology/em.py)",
    "tol": "EM stops when the parameters change by less than this ...",
    "patience": "... for this many iterations in a row",
    "stride": "E-step sweep stride; null: sampler.default_stride(N)",
    "n_single": "single-site moves per E-step sweep",
    "n_swap": "tail-swap steps per sweep (> 0: not in the thesis)",
    "min_burnin": "fewest burn-in sweeps of an E-step",
    "max_burnin": "most burn-in sweeps of an E-step",
    "mu0": "initial delay mean; null: from the data",
    "sd0": "initial delay sd; null: from the data",
    "min_sd": "floor of the delay sd; null: from the data",
    "ss_pseudocount": "pseudocount of the source/sink counts in the M-step (topology.em.mstep)",
    "a_pseudocount": "pseudocount of the transition counts in the M-step (topology.em.mstep)",
}


def _nonempty(v) -> bool:
    return isinstance(v, list) and len(v) > 0


def _reference_ok(r) -> bool:
    return is_number(r, finite=False) and not math.isnan(r) and r != math.inf


def _baselines_ok(b) -> bool:
    return isinstance(b, list) and all(x in _BASELINES for x in b) and len(set(b)) == len(b)


def _data_section():
    """The ``Data`` section."""
    from sensorcal_jax.runs.settings import Check, setting

    @dataclass(frozen=True)
    class Data:
        """The events: a simulated network (the simulator's keys) or ``file`` (an events CSV, docs/formats.md)."""

        file: str | None = setting(
            None, "an events CSV (docs/formats.md) instead of the simulator", kind="str", want="a path"
        )
        min_events: int = setting(DEFAULT_MIN_EVENTS, "data.file: sensors with fewer detections are left out", min=1)
        dead_time: float = setting(
            0.0,
            "data.file: detections of one sensor closer than this (seconds) are counted (0: off)",
            check=Check(min=0, want="a finite number >= 0 (seconds)"),
        )
        allow_case_variants: bool = setting(
            False, "data.file: labels that differ only in case (CAM-1, cam-1) are two sensors (false: an error)"
        )
        n_nodes: int = setting(12, "nodes of the simulated planar graph", min=2)
        edge_ratio: float = setting(
            2.0, "undirected edges per node; both directions simulated: 2.0 = 4 directed edges per node", gt=0
        )
        n_agents: int = setting(4, "agents walking the graph", min=1)
        n_observations: int = setting(8000, "detections simulated", min=1)
        white_noise: float = setting(0.0, "share of detections replaced by uniform noise")
        systematic_noise: float = setting(0.0, "share of detections from a systematic (stray) source")
        systematic_factor: float = setting(20.0, "rate factor of the systematic source")
        speed: float = setting(1.0, "agents' speed", gt=0)
        area: float = setting(100.0, "side of the square the nodes lie in", gt=0)

    return Data


def _ellis_section():
    """The ``Ellis`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class Ellis:
        """Ellis et al.: window = window_factor x M x (t_n - t_1) / n (M sensors, n events), bins = window / bins."""

        window_factor: float | None = setting(None, "window factor; null: ellis_topology's default", **_POS)
        bins: float | None = setting(None, "bins per window (needs window_factor)", **_POS)
        weight: float | None = setting(None, "weight; null: ellis_topology's default", **_POS)

    return Ellis


def _output_section():
    """The ``Output`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class Output:
        """What the run writes besides the summary."""

        plots: bool = setting(True, "write the PNG figures (--no-plots: false)", null=False)

    return Output


def _targets_section():
    """The ``Targets`` section."""
    from sensorcal_jax.runs.settings import setting

    @dataclass(frozen=True)
    class Targets:
        """The thesis' numbers checked (summary.json ``checks``); null: not checked; or a list of targets."""

        perfect_fraction_min: float | None = setting(None, "check perfect_fraction >= this", kind="number")
        worst_hamming_max: float | None = setting(None, "check max_hamming_per_edge <= this", kind="number")
        mean_hamming_max: float | None = setting(None, "check mean_hamming_per_edge <= this", kind="number")
        mean_err_a_max: float | None = setting(None, "check mean_err_a <= this", kind="number")
        mean_delay_mse_max: float | None = setting(None, "check mean_delay_mse <= this", kind="number")
        delay_mse_ratio_max: float | None = setting(
            None, "check delay_mse_ratio (vs reference_ln_ssl) <= this", kind="number"
        )
        ellis_mean_ratio_max: float | None = setting(None, "check ours / Ellis mean Hamming <= this", kind="number")
        ellis_never_better: bool | None = setting(None, "check no trial where Ellis beats ours", kind="bool")
        n_agents_correct_min: float | None = setting(None, "check n_agents_correct_fraction >= this", kind="number")
        selected_err_a_rank_max: float | None = setting(
            None, "check the selected cell's mean Err_A rank in the Level-Two grid <= this", kind="number"
        )

    return Targets


@functools.cache
def settings():
    """The config of ``experiments.topology``, declared once (Level One's keys from ``MCEMSettings``)."""
    from sensorcal_jax.runs.settings import Check, from_library, section, setting

    Data, Ellis, Output, Targets = _data_section(), _ellis_section(), _output_section(), _targets_section()

    positive = Check(kind="int", min=1, want="a positive integer")

    Inference = from_library(
        "Inference",
        MCEMSettings,
        _MCEM_DOCS,
        checks={"K": Check(kind="int", min=1, null=False)},
        null=True,  # null: the library default
        before={
            "n_agents": setting(None, "agents; null: Level Two over n_agents_grid", kind="int", min=1),
            "ln_ssl": setting(None, "ln source/sink likelihood; null: Level Two over ln_ssl_grid", kind="number"),
            "n_agents_grid": setting(
                [2, 3, 4, 5, 6, 7], "Level Two's agent counts", check=Check(fn=_nonempty, want="a non-empty list")
            ),
            "ln_ssl_grid": setting(
                [-7.0, -5.0, -3.0], "Level Two's ln SSL values", check=Check(fn=_nonempty, want="a non-empty list")
            ),
        },
        extra={
            "beta": setting(2.0, "Level Two shaping (thesis Table 3.2): beta"),
            "gamma": setting(0.9, "Level Two shaping: gamma"),
            "tau": setting(0.2, "Level Two shaping: tau"),
            "kappa": setting(2.0, "Level Two shaping: kappa"),
            "lam": setting(1.0, "Level Two shaping: lambda"),
            "per": setting("observation", "Level Two: the evidence normalised per observation (topology.level2)"),
            "sensors_only": setting(True, "A_simp over the sensor block (topology.level2)"),
            "batch": setting(False, "each N row of the Level-Two grid as one vmapped run (slower on 2 CPU cores)"),
            "reference_ln_ssl": setting(
                None,
                "a second Level-One run per trial with this ln SSL (e.g. -.inf: no source/sink outlier handling), "
                "scored beside the main run (Fig. 3.16)",
                check=Check(fn=_reference_ok, want="null, a number or -.inf"),
            ),
        },
        doc="Level One (``topology.em.MCEMSettings``) and Level Two.",
    )

    @dataclass(frozen=True)
    class Config:
        """``python -m experiments.topology CONFIG.yaml``."""

        name: str | None = setting(None, "the run's name; null: the config file's name", kind="str")
        seed: int = setting(0, "the random seed", check=Check(kind="int", min=0, want="an integer >= 0"))
        trials: int = setting(1, "simulated networks", check=positive)
        data: Data = section(Data, "the events")
        inference: Inference = section(Inference, "Level One and Level Two")
        baselines: list = setting(
            [],
            "baseline estimators scored on the same events: ellis (Ellis, Makris & Black 2003), mpz "
            "(Martin-Pryer-Zanetti with k = the true / given number of agents)",
            check=Check(fn=_baselines_ok, want=f"a list of distinct names from {list(_BASELINES)}"),
        )
        ellis: Ellis = section(Ellis, "the Ellis baseline's settings")
        output: Output = section(Output, "what is written")
        targets: Targets = section(Targets, "the checks")

    return Config


def mcem_settings(inf: dict) -> MCEMSettings:
    """The Level-One settings of an ``inference`` section: its ``MCEMSettings`` keys, a null one meaning the
    library default."""
    return MCEMSettings(**{f.name: inf[f.name] for f in fields(MCEMSettings) if inf[f.name] is not None})


_POS = {"check": None, "kind": "number", "gt": 0, "want": "null or a finite number > 0"}


def resolve_config(raw: dict) -> dict:
    from sensorcal_jax.runs.settings import defaults, validate
    from sensorcal_jax.runs.targets import split_listed

    raw, listed = split_listed(raw)  # targets as data (sensorcal_jax.runs.targets) instead of named thresholds
    cfg = merge_defaults(raw, defaults(settings()))
    if listed is not None:
        cfg["targets"] = listed
    d = raw.get("data") or {}
    if cfg["data"]["file"] is not None:
        sim_keys = [k for k in d if k not in ("file", "min_events", "dead_time", "allow_case_variants")]
        if sim_keys:
            raise ConfigError(f"config: data.file given together with simulator keys {sim_keys}; use one or the other")
        if cfg["trials"] != 1:
            raise ConfigError("config: trials must be 1 when data.file names one network")
    else:
        for k in ("min_events", "dead_time", "allow_case_variants"):
            if k in d:
                raise ConfigError(
                    f"config: data.{k} applies to data.file only (the simulator writes no duplicates or stray sensors)"
                )
    validate(cfg, settings())
    inf = cfg["inference"]
    mcem_settings(inf)  # the Level-One settings' own errors, before anything runs
    if inf["reference_ln_ssl"] is not None and (inf["n_agents"] is None or inf["ln_ssl"] is None):
        raise ConfigError(
            "config: inference.reference_ln_ssl needs both inference.n_agents and inference.ln_ssl "
            "(it compares two Level-One runs)"
        )
    if cfg["ellis"]["bins"] is not None and cfg["ellis"]["window_factor"] is None:
        raise ConfigError("config: ellis.bins needs ellis.window_factor")
    return cfg


# (check name, targets key, aggregate key, comparison, note after the target value)
_CHECKS = (
    ("perfect_fraction", "perfect_fraction_min", "perfect_fraction", ">=", ""),
    ("worst_hamming", "worst_hamming_max", "max_hamming_per_edge", "<=", ""),
    ("mean_hamming", "mean_hamming_max", "mean_hamming_per_edge", "<=", ""),
    ("mean_err_a", "mean_err_a_max", "mean_err_a", "<=", ""),
    ("mean_delay_mse", "mean_delay_mse_max", "mean_delay_mse", "<=", ""),
    ("delay_mse_ratio", "delay_mse_ratio_max", "delay_mse_ratio", "<=", " (vs reference_ln_ssl run)"),
    ("ellis_mean_ratio", "ellis_mean_ratio_max", "ellis_mean_ratio", "<=", " (ours / Ellis mean Hamming)"),
    ("n_agents_correct", "n_agents_correct_min", "n_agents_correct_fraction", ">=", ""),
    (
        "selected_err_a_rank",
        "selected_err_a_rank_max",
        "selected_err_a_rank_mean",
        "<=",
        " (mean over graphs of the selected cell's Err_A rank in the grid)",
    ),
)


def legacy_targets(t: dict) -> list[dict]:
    """The named thresholds of a ``targets:`` mapping (the shipped configs' form) as target data."""
    out = [
        {"name": name, "metric": akey, "max" if op == "<=" else "min": t[tkey], "target": f"{op} {t[tkey]}{note}"}
        for name, tkey, akey, op, note in _CHECKS
        if t.get(tkey) is not None
    ]
    if t.get("ellis_never_better"):
        out.append(
            {
                "name": "ellis_never_better",
                "metric": "trials_worse_than_ellis",
                "equals": 0,
                "target": "== 0 trials where Ellis beats ours",
            }
        )
    return out
