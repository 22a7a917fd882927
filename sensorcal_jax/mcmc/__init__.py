"""Model-agnostic MCMC: single-site Metropolis, scale adaptation, multi-chain runner, diagnostics."""
from . import adaptation, diagnostics, multi_chain, single_site
from .adaptation import scale_adaptation
from .multi_chain import sample_chains
from .single_site import SingleSiteState, SweepInfo, build_sweep, sweep_randomness

__all__ = [
    "adaptation", "diagnostics", "multi_chain", "single_site", "scale_adaptation",
    "sample_chains", "SingleSiteState", "SweepInfo", "build_sweep", "sweep_randomness",
]
