"""The import graph of sensorcal_jax, read from the source with ``ast`` (nothing is imported to build it).

Every ``import`` statement counts, those inside function bodies included: a cycle held together by an import
deferred into a function still says two modules each need the other, and the day someone hoists it the
package stops importing.

- **Nodes** are the modules of ``sensorcal_jax`` (a package is its ``__init__``).  **Edges**: ``import a.b``
  and ``from a import b`` (``a.b`` when that is a module, else ``a``; relative forms resolved) point at the
  module loaded, plus each package ``__init__`` on the way that is not one of the importer's own packages
  (``from ..models.range import x`` in ``localization.range.pslp`` also runs ``models/__init__``).
- **No cycle**, named in full when there is one: move the shared piece to the lower module or a new small
  one (``localization.range.settings``, ``topology.ordering.delays``, ``acquisition.sink_cli`` did that).
- **The arrows of docs/design.md**: ``mcmc`` imports nothing else of ours; ``acquisition`` reaches no module
  that imports JAX; the library never imports ``experiments`` (the drivers import the library); and the two
  rooms of ``localization`` (Ch.6 ``range``, Ch.7 ``robot``) never import each other.
- **Deferred imports** (inside a function body) are the exception and say why, on the import's own line::

      import gtsam  # deferred: gtsam is optional (the [bench] extra)

  The convention is a trailing comment that starts ``# deferred:`` followed by the reason; good reasons keep
  an optional dependency optional (gtsam, the hardware packages), keep a module free of a heavy one that its
  users don't need (JAX out of ``models.measurement``'s NumPy path, pyplot and arviz until something is
  plotted or saved).  An import of one of our own modules is never deferred to dodge a cycle: that is the
  cycle the first test refuses.
"""

from __future__ import annotations

import ast
import pathlib
import re

import networkx as nx
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = "sensorcal_jax"
DEFERRED = re.compile(r"#\s*deferred:\s*\S")

JAX = ("jax", "jaxlib", "blackjax", "optax")


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


class Module:
    def __init__(self, path: pathlib.Path):
        self.path = path
        self.rel = path.relative_to(ROOT).as_posix()
        self.name = _module_name(path)
        self.is_package = path.name == "__init__.py"
        self.source = path.read_text()
        self.lines = self.source.splitlines()
        self.tree = ast.parse(self.source, str(path))
        self.imports: list[tuple[ast.stmt, bool]] = []  # (statement, deferred into a function body)
        self._collect(self.tree, False)

    def _collect(self, node, in_function):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                self.imports.append((child, in_function))
            self._collect(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    @property
    def package(self) -> list[str]:
        parts = self.name.split(".")
        return parts if self.is_package else parts[:-1]

    def targets(self, node) -> list[tuple[str, str | None]]:
        """(module, imported name or None) per name of one statement, relative forms made absolute."""
        if isinstance(node, ast.Import):
            return [(a.name, None) for a in node.names]
        base = node.module or ""
        if node.level:
            pkg = self.package[: len(self.package) - (node.level - 1)]
            base = ".".join(pkg + ([base] if base else []))
        return [(base, a.name) for a in node.names]


MODULES = {m.name: m for m in (Module(p) for p in sorted((ROOT / PACKAGE).rglob("*.py")))}


def _resolve(module: str, name: str | None) -> str | None:
    """The module of ours that ``from module import name`` (or ``import module``) loads, or None."""
    if name is not None and f"{module}.{name}" in MODULES:
        return f"{module}.{name}"
    while module and module not in MODULES:
        module = module.rpartition(".")[0]
    return module or None


def _edges(m: Module):
    """(target module, statement, deferred) for each module of ours that ``m``'s statements load."""
    own = {".".join(m.name.split(".")[:k]) for k in range(1, len(m.name.split(".")) + 1)}
    for node, deferred in m.imports:
        for module, name in m.targets(node):
            target = _resolve(module, name)
            if target is None:
                continue
            parts = target.split(".")
            for k in range(1, len(parts)):  # packages whose __init__ runs on the way
                pkg = ".".join(parts[:k])
                if pkg not in own and pkg in MODULES:
                    yield pkg, node, deferred
            if target != m.name:
                yield target, node, deferred


def _graph() -> nx.DiGraph:
    g = nx.DiGraph()
    g.add_nodes_from(MODULES)
    for m in MODULES.values():
        for target, node, _ in _edges(m):
            g.add_edge(m.name, target, line=f"{m.rel}:{node.lineno}")
    return g


def _raw_imports(m: Module):
    """Every absolute module name ``m`` imports (ours or not), with the statement."""
    for node, deferred in m.imports:
        for module, _ in m.targets(node):
            yield module, node, deferred


def test_the_graph_sees_every_module():
    g = _graph()
    assert "sensorcal_jax.localization.range.pslp" in g and "sensorcal_jax.mcmc.runner" in g
    assert g.has_edge("sensorcal_jax.localization.range.pslp_stage", "sensorcal_jax.mcmc.runner")
    assert g.number_of_edges() > 200


def test_no_import_cycle():
    g = _graph()
    cycles = sorted(nx.simple_cycles(g), key=len)
    described = []
    for c in cycles[:10]:
        steps = [f"{a} -> {b} ({g.edges[a, b]['line']})" for a, b in zip(c, c[1:] + c[:1])]
        described.append("\n  ".join(steps))
    assert not cycles, f"{len(cycles)} import cycle(s); the shortest:\n  " + "\n\n  ".join(described)


def test_mcmc_imports_nothing_else_of_ours():
    bad = [
        f"{m.rel}:{node.lineno} imports {target}"
        for m in MODULES.values()
        if m.name.startswith(f"{PACKAGE}.mcmc")
        for target, node, _ in _edges(m)
        if not target.startswith(f"{PACKAGE}.mcmc")
    ]
    assert not bad, "mcmc is the core every chapter uses; it imports no chapter:\n" + "\n".join(bad)


def _imports_jax(m: Module) -> list[str]:
    return [
        f"{m.rel}:{node.lineno}"
        for module, node, _ in _raw_imports(m)
        if module.split(".")[0] in JAX or module.startswith(f"{PACKAGE}.mcmc") or module.startswith(f"{PACKAGE}.models")
    ]


def test_acquisition_reaches_no_module_that_imports_jax():
    g = _graph()
    acq = [n for n in g if n.startswith(f"{PACKAGE}.acquisition")]
    reached = set(acq).union(*(nx.descendants(g, n) for n in acq))
    bad = {n: _imports_jax(MODULES[n]) for n in sorted(reached) if _imports_jax(MODULES[n])}
    assert not bad, f"acquisition runs on small boards without JAX; these modules it reaches import JAX: {bad}"


def test_library_never_imports_the_experiments():
    bad = [
        f"{m.rel}:{node.lineno} imports {module}"
        for m in MODULES.values()
        for module, node, _ in _raw_imports(m)
        if module.split(".")[0] in ("experiments", "tests")
    ]
    assert not bad, "the drivers import the library, never the reverse:\n" + "\n".join(bad)


@pytest.mark.parametrize("room, other", [("range", "robot"), ("robot", "range")])
def test_the_localization_rooms_do_not_import_each_other(room, other):
    here, there = f"{PACKAGE}.localization.{room}", f"{PACKAGE}.localization.{other}"
    bad = [
        f"{m.rel}:{node.lineno} imports {target}"
        for m in MODULES.values()
        if m.name == here or m.name.startswith(here + ".")
        for target, node, _ in _edges(m)
        if target == there or target.startswith(there + ".")
    ]
    assert not bad, "Ch.6 and Ch.7 share models and mcmc, not each other:\n" + "\n".join(bad)


def _has_reason(m: Module, node) -> bool:
    first = m.lines[node.lineno - 1]
    last = m.lines[node.end_lineno - 1]
    return bool(DEFERRED.search(first) or DEFERRED.search(last))


def test_deferred_imports_say_why():
    bad = [
        f"{m.rel}:{node.lineno}: {m.lines[node.lineno - 1].strip()}"
        for m in MODULES.values()
        for node, deferred in m.imports
        if deferred and not _has_reason(m, node)
    ]
    assert not bad, (
        "an import inside a function body needs a reason on its line (`# deferred: ...`, see this module's "
        "docstring), else belongs at the module's top:\n" + "\n".join(bad)
    )


def test_no_deferred_import_of_our_own_modules_without_a_reason():
    """The rule the issue asked for, apart from the general one above: an import of one of our own modules
    inside a function is how a cycle hides; it needs its reason (and the cycle test still sees it)."""
    bad = [
        f"{m.rel}:{node.lineno}: {m.lines[node.lineno - 1].strip()}"
        for m in MODULES.values()
        for node, deferred in m.imports
        if deferred and any(_resolve(mod, name) for mod, name in m.targets(node)) and not _has_reason(m, node)
    ]
    assert not bad, "\n".join(bad)


def test_the_rule_catches_a_bare_deferred_import(tmp_path):
    """The checker itself, on a module written for it: a bare deferred import fails, a reasoned one passes."""
    src = "def f():\n    from .models import range\ndef g():\n    import gtsam  # deferred: gtsam is optional\n"
    p = ROOT / PACKAGE / "_probe_for_test.py"
    m = Module.__new__(Module)
    m.path, m.rel, m.name, m.is_package = p, "sensorcal_jax/_probe_for_test.py", f"{PACKAGE}._probe_for_test", False
    m.source, m.lines, m.tree, m.imports = src, src.splitlines(), ast.parse(src), []
    m._collect(m.tree, False)
    verdicts = [(node.lineno, deferred, _has_reason(m, node)) for node, deferred in m.imports]
    assert verdicts == [(2, True, False), (4, True, True)]
    assert [t for n, _ in m.imports for t in (_resolve(*x) for x in m.targets(n))] == [
        f"{PACKAGE}.models.range",
        None,
    ]


# The rooms and what each may import (docs/architecture.md shows this table). A room is a package of the
# library, its sub-rooms listed separately; a top-level module is its own room; the deprecated shims
# (``_deprecated`` and the old paths that call it) are outside the rule.
ROOMS = {
    "mcmc": set(),
    "models": {"mcmc"},
    "acquisition": set(),
    "io": {"models", "acquisition"},
    "sim": {"models", "io"},
    "localization/range": {"mcmc", "models", "io", "sim", "_lazy", "figstyle"},
    "localization/robot": {"mcmc", "models", "io", "sim", "figstyle"},
    "topology": {"mcmc", "models", "io", "sim", "topology/ordering", "figstyle"},
    "topology/ordering": {"mcmc", "models", "io", "sim", "topology", "figstyle"},
    "exploration": {"mcmc", "models", "io", "sim", "figstyle"},
    # "localization": the package __init__ on the way to localization/range (its exports load on first use)
    "posterior_cloud": {"localization", "localization/range", "figstyle"},
    "runs": {"posterior_cloud", "topology", "topology/ordering", "localization", "localization/range", "figstyle"},
    "localization": {"localization/range", "localization/robot", "_lazy"},
    "_lazy": set(),  # the packages' lazy exports (plain importlib)
    "figstyle": set(),  # the figures' legends and saving (matplotlib only, deferred)
}
SHIMS = {"_deprecated"}


def _room(module: str) -> str:
    parts = module.split(".")[1:]
    if not parts:
        return ""
    if parts[0] in ("localization", "topology") and len(parts) > 1 and parts[1] in ("range", "robot", "ordering"):
        return f"{parts[0]}/{parts[1]}"
    return parts[0]


def _is_shim(module: str) -> bool:
    m = MODULES.get(module)
    return m is not None and any(t == f"{PACKAGE}._deprecated" for t, _, _ in _edges(m) if not m.is_package)


def test_every_room_imports_only_the_rooms_below_it():
    """Each arrow between two rooms is in ROOMS (the package top ``sensorcal_jax/__init__`` may import any)."""
    bad = []
    for m in MODULES.values():
        room = _room(m.name)
        if room in ("", *SHIMS) or _is_shim(m.name):
            continue
        assert room in ROOMS, f"{m.rel}: room {room!r} is not in ROOMS: say what it may import"
        for target, node, _ in _edges(m):
            there = _room(target)
            if there in (room, "", *SHIMS) or _is_shim(target):
                continue
            if there not in ROOMS[room]:
                bad.append(f"{m.rel}:{node.lineno}: {room} imports {there} ({target})")
    assert not bad, "an arrow the layering does not allow (ROOMS, docs/architecture.md):\n" + "\n".join(bad)
