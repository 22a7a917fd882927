"""The module paths issue 27 moved (``sensorcal_jax._deprecated``): each old path warns and is the new module's
objects; the packages and everything they export import without a warning; no project code uses an old path."""

from __future__ import annotations

import ast
import importlib
import pathlib
import pkgutil
import subprocess
import sys
import types
import warnings

import pytest

import sensorcal_jax
from sensorcal_jax._deprecated import BECAME_PACKAGE, MOVED

ROOT = pathlib.Path(__file__).resolve().parents[1]

# runs.py still imports topology.ordering_result: the driver-framework branch moves that file (issue 27) and
# fixes the line there; the exemption names this path only, so the moved file is checked.
PENDING = {"sensorcal_jax/runs.py"}


def _packages() -> list[str]:
    out = ["sensorcal_jax"]
    for info in pkgutil.walk_packages(sensorcal_jax.__path__, "sensorcal_jax."):
        if info.ispkg:
            out.append(info.name)
    return out


def _fresh_import(name: str):
    """Import ``name`` anew (the warning is issued once per import, at module execution)."""
    sys.modules.pop(name, None)
    return importlib.import_module(name)


@pytest.mark.parametrize("old", sorted(MOVED))
def test_old_module_warns_and_is_the_new_one(old):
    new = importlib.import_module(MOVED[old])
    with pytest.warns(DeprecationWarning, match=rf"{old} is deprecated.*import {MOVED[old]}"):
        shim = _fresh_import(old)
    names = [n for n in vars(new) if not (n.startswith("__") and n.endswith("__"))]
    assert names
    for n in names:  # private ones included: tests and notebooks reached them through the old path
        assert getattr(shim, n) is getattr(new, n), n
    assert list(shim.__all__) == list(getattr(new, "__all__", shim.__all__))
    assert set(dir(shim)) >= set(names)
    with pytest.raises(AttributeError):
        _ = shim.no_such_name_here


def test_the_old_module_warns_at_the_importing_line(tmp_path):
    """stacklevel: the warning names the user's file, not the shim or importlib."""
    script = tmp_path / "user_script.py"
    script.write_text("import sensorcal_jax.localization.pslp\n")
    out = subprocess.run(
        [sys.executable, "-W", "always::DeprecationWarning", str(script)],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    assert "user_script.py:1: DeprecationWarning: sensorcal_jax.localization.pslp is deprecated" in out.stderr


@pytest.mark.parametrize("package", sorted(BECAME_PACKAGE))
def test_module_that_became_a_package_hands_out_its_old_names(package):
    pkg = importlib.import_module(package)
    new = importlib.import_module(BECAME_PACKAGE[package])
    submodules = {m.name for m in pkgutil.iter_modules(pkg.__path__)}
    exported = set(pkg.__all__)
    old_names = [
        n
        for n, v in vars(new).items()
        if not n.startswith("__") and not isinstance(v, types.ModuleType) and n not in submodules
    ]
    assert old_names
    for n in old_names:
        if n in exported:
            with warnings.catch_warnings():
                warnings.simplefilter("error", DeprecationWarning)
                assert getattr(pkg, n) is getattr(new, n)
        else:
            with pytest.warns(DeprecationWarning, match=rf"{package}\.{n} is deprecated"):
                assert getattr(pkg, n) is getattr(new, n)
    with pytest.raises(AttributeError):
        _ = pkg.no_such_name_here
    for sub in submodules:  # `from package import submodule` still imports the submodule
        assert isinstance(importlib.import_module(f"{package}.{sub}"), types.ModuleType)


def test_packages_and_their_exports_import_without_a_warning():
    """``python -W error::DeprecationWarning``: every package, every name its ``__all__`` exports, and the
    top level's lazy names (``sc.metrics``, ``sc.plots``, ``sc.load_run``)."""
    code = (
        "import importlib\n"
        f"for name in {_packages()!r}:\n"
        "    mod = importlib.import_module(name)\n"
        "    for attr in getattr(mod, '__all__', []):\n"
        "        getattr(mod, attr)\n"
        "import sensorcal_jax as sc\n"
        "sc.metrics.crlb, sc.plots.plot_range_posterior, sc.load_run\n"
        "from sensorcal_jax.localization import localize, PSLPSettings, localize_robot, RobotSettings\n"
        "from sensorcal_jax.topology import order_topology, OrderingResult, infer_topology\n"
        "print('ok')\n"
    )
    out = subprocess.run(
        [sys.executable, "-W", "error::DeprecationWarning", "-c", code], capture_output=True, text=True, cwd=ROOT
    )
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-3000:]


def _project_files():
    for top in ("sensorcal_jax", "experiments", "tests"):
        yield from sorted((ROOT / top).rglob("*.py"))


def _is_shim(tree) -> bool:
    return any(isinstance(n, ast.ImportFrom) and n.module and n.module.endswith("_deprecated") for n in ast.walk(tree))


def test_no_project_code_imports_an_old_path():
    exported = {p: set(importlib.import_module(p).__all__) for p in BECAME_PACKAGE}
    submodules = {
        p: {m.name for m in pkgutil.iter_modules(importlib.import_module(p).__path__)} for p in BECAME_PACKAGE
    }
    bad = []
    for p in _project_files():
        rel = p.relative_to(ROOT).as_posix()
        if rel in PENDING or rel == "tests/test_deprecated_paths.py":
            continue
        tree = ast.parse(p.read_text())
        if _is_shim(tree) or rel == "sensorcal_jax/_deprecated.py":
            continue
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        pkg = parts[:-1]
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                mods = [(a.name, None) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(pkg[: len(pkg) - (node.level - 1)] + ([base] if base else []))
                mods = [(base, a.name) for a in node.names]
            else:
                continue
            for mod, name in mods:
                full = f"{mod}.{name}" if name else mod
                if mod in MOVED or full in MOVED:
                    bad.append(f"{rel}:{node.lineno}: {full}")
                elif mod in BECAME_PACKAGE and name not in exported[mod] | submodules[mod] | {"*"}:
                    bad.append(f"{rel}:{node.lineno}: {mod}.{name} (now {BECAME_PACKAGE[mod]}.{name})")
    assert not bad, "project code on a deprecated path:\n" + "\n".join(bad)
