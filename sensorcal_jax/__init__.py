"""sensorcal_jax: probabilistic inference for sensor network self-calibration (JAX).

    import sensorcal_jax as sc
    data = sc.sim.simulate_range_network(seed=0)
    post = sc.localization.localize(data, seed=0)
    post.summary(); post.plot(); post.to_netcdf("posterior.nc")

Subpackages load on first attribute access (``sc.sim``, ``sc.localization``,
``sc.topology``, ``sc.exploration``, ``sc.io``, ``sc.mcmc``, ``sc.models``,
``sc.metrics``, ``sc.plots``, ``sc.acquisition``), so ``import sensorcal_jax``
alone imports no JAX, and the acquisition side stays JAX-free on small boards.
``sc.load_run(path)`` (``sensorcal_jax.runs``) reads a run folder back (docs/notebooks.md).
"""

import importlib

__version__ = "0.1.0"

_SUBMODULES = (
    "sim",
    "localization",
    "topology",
    "exploration",
    "io",
    "mcmc",
    "models",
    "acquisition",
)

# Ch.6's scores and figures, which lived at the top level before the chapters got their rooms: ``sc.metrics``
# and ``sc.plots`` stay short names for them (no warning; ``import sensorcal_jax.metrics`` is the deprecated path).
_ALIASES = {"metrics": "localization.range.metrics", "plots": "localization.range.plots"}

_FUNCTIONS = {"load_run": "runs"}  # name -> module, imported on first use

__all__ = list(_SUBMODULES) + list(_ALIASES) + list(_FUNCTIONS) + ["__version__"]


def __getattr__(name):
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    if name in _ALIASES:
        return importlib.import_module(f".{_ALIASES[name]}", __name__)
    if name in _FUNCTIONS:
        return getattr(importlib.import_module(f".{_FUNCTIONS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_SUBMODULES) | set(_ALIASES) | set(_FUNCTIONS))
