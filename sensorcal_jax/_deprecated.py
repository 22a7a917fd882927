"""Module paths that moved when the chapters got their rooms (issue 27), kept for one release.

Each old module is a three-line shim that calls :func:`alias`: importing it warns (``DeprecationWarning``,
attributed to the importing line) and every attribute, private ones included, is the new module's own
object.  Two old modules became packages at the same path (``localization.robot``: was ``robot.py``;
``topology.ordering``: was ``ordering.py``); the package exports its chapter's API with no warning, and
its ``__getattr__`` hands the old module's other names out through :func:`moved_attribute`, with the
warning.  ``topology.ordering_bench`` has no shim: a benchmark, now ``experiments/_ordering_bench.py``,
and the library does not import the experiments.
"""

from __future__ import annotations

import importlib
import pkgutil
import types
import warnings

_L = "sensorcal_jax.localization"
_T = "sensorcal_jax.topology"

MOVED = {  # old module -> new module
    "sensorcal_jax.metrics": f"{_L}.range.metrics",
    "sensorcal_jax.metrics_sparse": f"{_L}.range.metrics_sparse",
    "sensorcal_jax.plots": f"{_L}.range.plots",
    f"{_L}.baselines": f"{_L}.range.baselines",
    f"{_L}.posterior": f"{_L}.range.posterior",
    f"{_L}.prepare": f"{_L}.range.prepare",
    f"{_L}.proposals": f"{_L}.range.proposals",
    f"{_L}.pslp": f"{_L}.range.pslp",
    f"{_L}.range_init": f"{_L}.range.initial_map",
    f"{_L}.range_laplace": f"{_L}.range.laplace",
    f"{_L}.reference": f"{_L}.range.reference",
    f"{_L}.ekf": f"{_L}.robot.ekf",
    f"{_L}.ekf_mcmc": f"{_L}.robot.ekf_mcmc",
    f"{_L}.filters_reference": f"{_L}.robot.filters_reference",
    f"{_L}.gtsam_ml": f"{_L}.robot.gtsam_ml",
    f"{_L}.rbpf": f"{_L}.robot.rbpf",
    f"{_L}.robot_compare": f"{_L}.robot.compare",
    f"{_L}.robot_laplace": f"{_L}.robot.laplace",
    f"{_L}.robot_map": f"{_L}.robot.optimize",
    f"{_L}.robot_metrics": f"{_L}.robot.metrics",
    f"{_L}.robot_posterior": f"{_L}.robot.posterior",
    f"{_L}.robot_sampler_reference": f"{_L}.robot.sampler_reference",
    f"{_T}.ordering_infer": f"{_T}.ordering.infer",
    f"{_T}.ordering_nico": f"{_T}.ordering.nico",
    f"{_T}.ordering_reference": f"{_T}.ordering.reference",
    f"{_T}.ordering_result": f"{_T}.ordering.result",
    f"{_T}.ordering_warm": f"{_T}.ordering.warm_start",
}

BECAME_PACKAGE = {  # old module, now a package at the same path -> the module that holds its contents
    f"{_L}.robot": f"{_L}.robot.sampler",
    f"{_T}.ordering": f"{_T}.ordering.cover",
}


def _message(old: str, new: str) -> str:
    return f"{old} is deprecated and goes in the next release: import {new} (issue 27 moved it)"


def alias(old: str):
    """For the shim module ``old``: warn, and return ``(new module, __getattr__, __dir__, __all__)``."""
    new = MOVED[old]
    warnings.warn(_message(old, new), DeprecationWarning, stacklevel=3)  # 3: the line that imports the shim
    mod = importlib.import_module(new)

    def __getattr__(name):
        return getattr(mod, name)

    def __dir__():
        return dir(mod)

    exported = getattr(mod, "__all__", None)
    if exported is None:
        exported = [n for n in vars(mod) if not n.startswith("_")]
    return mod, __getattr__, __dir__, list(exported)


def moved_attribute(package: str, name: str):
    """``package.name`` for a name of the module that ``package`` was: the object, with a warning.

    Raises ``AttributeError`` for dunders, for the package's own submodules (so that ``from package import
    submodule`` imports it) and for names the old module did not define."""
    if name.startswith("__"):
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    pkg = importlib.import_module(package)
    if name in {m.name for m in pkgutil.iter_modules(pkg.__path__)}:
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    new = BECAME_PACKAGE[package]
    mod = importlib.import_module(new)
    try:
        value = vars(mod)[name]
    except KeyError:
        raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
    if isinstance(value, types.ModuleType):
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    warnings.warn(_message(f"{package}.{name}", f"{new}.{name}"), DeprecationWarning, stacklevel=3)
    return value
