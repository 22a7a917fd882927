"""Lazy package attributes: names imported from a submodule on first use (PEP 562).

    __getattr__, __dir__ = lazy_exports(__name__, globals(), {"localize": "pslp", ...})

A name of the table is ``getattr(submodule, name)``, its submodule imported then; any other name that is a
submodule not imported yet is imported; anything else is an ``AttributeError``.  Plain ``importlib``, so a
package that uses it stays as light (JAX-free) as its table's submodules.
"""

from __future__ import annotations

import importlib
import importlib.util

__all__ = ["lazy_exports"]


def lazy_exports(package: str, namespace: dict, exports: dict[str, str]):
    """``(__getattr__, __dir__)`` for the package ``package`` (its ``__name__``; ``namespace``: its ``globals()``)
    that hand out ``exports`` (name -> submodule, relative to the package)."""

    def __getattr__(name):
        if name in exports:
            return getattr(importlib.import_module(f".{exports[name]}", package), name)
        if importlib.util.find_spec(f"{package}.{name}") is not None:  # a submodule not imported yet
            return importlib.import_module(f".{name}", package)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
