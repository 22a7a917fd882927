"""Model-agnostic MCMC: the kernel contract (``base``), single-site and coloured (class-parallel) Metropolis,
move-type kernels, scale adaptation, one runner, diagnostics."""

from . import adaptation, base, coloured, diagnostics, moves, multi_chain, runner, sharding, single_site
from .adaptation import scale_adaptation
from .base import Info, State, compose, concat_infos, metropolis, split_last
from .coloured import build_coloured_sweep, colour_classes, coloured_randomness
from .diagnostics import ess, psrf, split_rhat
from .moves import MoveInfo
from .multi_chain import sample_chains
from .runner import (
    BurnInResult,
    DrawResult,
    Plateau,
    StopRule,
    Tuning,
    acceptance_counts,
    map_chains,
    run,
    sample_until,
    stop_rule,
)
from .sharding import shard_axis
from .single_site import SamplingAlgorithm, SingleSiteState, SweepInfo, build_sweep, sweep_randomness

__all__ = [
    "adaptation",
    "base",
    "Info",
    "State",
    "compose",
    "concat_infos",
    "metropolis",
    "split_last",
    "DrawResult",
    "BurnInResult",
    "map_chains",
    "coloured",
    "build_coloured_sweep",
    "colour_classes",
    "coloured_randomness",
    "diagnostics",
    "moves",
    "multi_chain",
    "runner",
    "sharding",
    "shard_axis",
    "single_site",
    "scale_adaptation",
    "sample_chains",
    "SingleSiteState",
    "SweepInfo",
    "build_sweep",
    "sweep_randomness",
    "SamplingAlgorithm",
    "MoveInfo",
    "Tuning",
    "Plateau",
    "StopRule",
    "acceptance_counts",
    "run",
    "sample_until",
    "stop_rule",
    "psrf",
    "split_rhat",
    "ess",
]
