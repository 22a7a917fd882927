"""Settings declared once: a driver's config sections as frozen dataclasses whose fields carry their documentation
and their checks; validation, the resolved config's defaults and the ``docs/configs.md`` tables come from them.

A section is a frozen dataclass; each field is a :func:`setting` (a leaf: default, doc, kind, range, choices) or
a :func:`section` (a nested mapping)::

    @dataclass(frozen=True)
    class Data:
        n_sensors: int = setting(40, "free sensors of the simulated network", min=1)
        area: float = setting(100.0, "side of the square", gt=0)

    @dataclass(frozen=True)
    class Config:
        seed: int = setting(0, "the random seed")
        data: Data = section(Data, "the network: a simulator's keys or a file")

    cfg = resolve(raw, Config)     # nested dict: defaults filled, unknown keys / wrong types / ranges refused

Where the library already has frozen settings (``PSLPSettings``, ``MCEMSettings``, ``RobotSettings``),
:func:`from_library` builds the section from ``dataclasses.fields`` of that class (its defaults, in its order) and
adds the docs and checks the runs layer knows, so nothing is declared twice.  An error names the key path and what
is wrong (``config: data.n_sensors must be an integer >= 1, got -3``; the command line replaces ``config`` by the
config file's path).  :func:`undocumented` lists fields without a doc (a test keeps it empty) and
:func:`render_section` writes a section's markdown table; ``python -m sensorcal_jax.runs docs`` refreshes the
generated tables of ``docs/configs.md`` (between ``<!-- settings: MODULE:NAME -->`` and ``<!-- end settings -->``;
``MODULE.NAME`` is the driver's top-level section, or a function returning it).
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import math
import numbers
import os
import re
import sys
from dataclasses import dataclass, field

from .config import ConfigError, merge_defaults

__all__ = [
    "setting",
    "section",
    "Check",
    "from_library",
    "defaults",
    "validate",
    "resolve",
    "undocumented",
    "render_section",
    "render_docs",
    "docs_main",
    "load_declaration",
    "is_int",
    "is_number",
]


def is_int(v, lo=None) -> bool:
    """An integer (a NumPy one too), not a boolean, and ``>= lo`` when given: the checks a driver's cross-field
    rules need beyond its declaration."""
    return isinstance(v, numbers.Integral) and not isinstance(v, bool) and (lo is None or v >= lo)


def is_number(v, finite: bool = True) -> bool:
    """A real number, not a boolean (finite unless ``finite=False``)."""
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and (not finite or math.isfinite(v))


_MUTABLE = (list, dict, tuple)


@dataclass(frozen=True)
class Check:
    """What :func:`validate` checks of a leaf beyond its type (merge_defaults checks the type against the default).

    ``min`` / ``max`` inclusive and ``gt`` / ``lt`` exclusive bounds of a number (finite when bounded);
    ``choices`` the allowed values; ``null`` whether null is allowed (default: when the default is null);
    ``integer`` an integer (not a boolean); ``want`` the wording of the requirement in the error and the table
    (default: derived from the others); ``fn`` a custom check ``value -> bool`` (with ``want``).
    """

    kind: str | None = None  # int | number | bool | str | list | any (default: from the default's type)
    min: float | None = None
    max: float | None = None
    gt: float | None = None
    lt: float | None = None
    choices: tuple | None = None
    null: bool | None = None
    want: str | None = None
    fn: object = None

    def describe(self, default) -> str:
        """The requirement in words: ``an integer >= 1``, ``null or a number in (0, 1)``, ``one of a | b``."""
        if self.want:
            return self.want
        kind = self.kind or _kind_of(default)
        if self.choices is not None:
            text = "one of " + ", ".join(str(c) for c in self.choices)
        else:
            text = {
                "int": "an integer",
                "number": "a number",
                "bool": "true or false",
                "str": "a string",
                "list": "a list",
                "any": "any value",
            }[kind]
            lo = (">=", self.min) if self.min is not None else ((">", self.gt) if self.gt is not None else None)
            hi = ("<=", self.max) if self.max is not None else (("<", self.lt) if self.lt is not None else None)
            if lo and hi:
                text += (
                    f" in {'[' if lo[0] == '>=' else '('}{_num(lo[1])}, {_num(hi[1])}{']' if hi[0] == '<=' else ')'}"
                )
            elif lo:
                text += f" {lo[0]} {_num(lo[1])}"
            elif hi:
                text += f" {hi[0]} {_num(hi[1])}"
        if self.allows_null(default):
            text = "null or " + text
        return text

    def allows_null(self, default) -> bool:
        return default is None if self.null is None else self.null

    def ok(self, value, default) -> bool:
        if value is None:
            return self.allows_null(default)
        if self.choices is not None and value not in self.choices:
            return False
        kind = self.kind or _kind_of(default)
        bounded = any(b is not None for b in (self.min, self.max, self.gt, self.lt))
        if not _is_kind(value, kind):
            return False
        if bounded:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                return False
            if self.min is not None and value < self.min:
                return False
            if self.max is not None and value > self.max:
                return False
            if self.gt is not None and value <= self.gt:
                return False
            if self.lt is not None and value >= self.lt:
                return False
        if self.fn is not None and not self.fn(value):
            return False
        return True


def _num(x) -> str:
    return str(int(x)) if isinstance(x, float) and x.is_integer() and abs(x) < 1e15 else str(x)


def _is_kind(value, kind: str) -> bool:
    if kind == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "str":
        return isinstance(value, str)
    if kind == "list":
        return isinstance(value, (list, tuple))
    return True


def _kind_of(default) -> str:
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, float):
        return "number"
    if isinstance(default, str):
        return "str"
    if isinstance(default, _MUTABLE):
        return "list"
    return "any"


def setting(default, doc: str, *, check: Check | None = None, **checks):
    """A leaf of a section: its default, its doc and its :class:`Check` (or the check's fields as keywords)."""
    chk = check if check is not None else Check(**checks)
    meta = {"doc": doc, "check": chk}
    if isinstance(default, _MUTABLE):
        return field(default_factory=lambda: copy.deepcopy(default), metadata=meta)
    return field(default=default, metadata=meta)


def section(cls, doc: str, *, open: bool = False):
    """A nested mapping of the config, declared by the frozen dataclass ``cls``; ``open``: any keys (no schema)."""
    return field(default_factory=cls, metadata={"doc": doc, "section": cls, "open": open})


def from_library(
    name: str,
    lib_cls,
    docs: dict[str, str],
    *,
    checks: dict[str, Check] | None = None,
    rename: dict[str, str] | None = None,
    before: dict | None = None,
    extra: dict | None = None,
    doc: str | None = None,
    null: bool | None = None,
    skip: tuple = (),
):
    """A section built from the library's frozen settings ``lib_cls``: one :func:`setting` per field of
    ``dataclasses.fields(lib_cls)`` with its default, the doc from ``docs`` (keyed by the library's name) and the
    check from ``checks``; ``rename`` maps a library name to the config's key (that key goes last, as the drivers'
    resolved configs have always listed it); ``before`` / ``extra`` add config-only leaves (name -> :func:`setting`)
    before / after the library's; ``null`` (when not None) is every library field's Check.null (e.g. true where a
    null value means "the library default"); ``lib_cls`` may be an instance (its values are the defaults) and
    ``skip`` names fields the config does not set."""
    rename = rename or {}
    checks = checks or {}
    lib_default = lib_cls() if isinstance(lib_cls, type) else lib_cls  # a class, or an instance: its values
    lib_cls = type(lib_default)
    fs = [(key, object, fld) for key, fld in (before or {}).items()]
    renamed = []
    for f in dataclasses.fields(lib_cls):
        if f.name in skip:
            continue
        value = getattr(lib_default, f.name)
        if isinstance(value, tuple):
            value = list(value)
        key = rename.get(f.name, f.name)
        chk = checks.get(f.name) or Check()
        if null is not None and chk.null is None:
            chk = dataclasses.replace(chk, null=null)
        spec = (key, object, setting(value, docs.get(f.name, ""), check=chk))
        (renamed if f.name in rename else fs).append(spec)
    for key, fld in (extra or {}).items():
        fs.append((key, object, fld))
    cls = dataclasses.make_dataclass(name, fs + renamed, frozen=True)
    cls.__doc__ = doc or f"The config section read into ``{lib_cls.__module__}.{lib_cls.__qualname__}``."
    cls.__library__ = lib_cls
    return cls


def _fields(cls):
    return dataclasses.fields(cls)


def defaults(cls) -> dict:
    """The nested dict of ``cls``'s defaults, in declaration order (``merge_defaults``'s ``defaults``)."""
    out = {}
    for f in _fields(cls):
        sec = f.metadata.get("section")
        if sec is not None:
            out[f.name] = {"__open__": True} if f.metadata.get("open") else defaults(sec)
        else:
            out[f.name] = f.default_factory() if f.default is dataclasses.MISSING else copy.deepcopy(f.default)
    return out


def validate(cfg: dict, cls, where: str = "") -> dict:
    """Check every leaf of the merged ``cfg`` against its :class:`Check`; ConfigError naming the key path."""
    for f in _fields(cls):
        key = f"{where}.{f.name}" if where else f.name
        sec = f.metadata.get("section")
        if sec is not None:
            if not f.metadata.get("open") and isinstance(cfg.get(f.name), dict):
                validate(cfg[f.name], sec, key)
            continue
        chk = f.metadata.get("check") or Check()
        default = f.default_factory() if f.default is dataclasses.MISSING else f.default
        v = cfg.get(f.name)
        if not chk.ok(v, default):
            raise ConfigError(f"config: {key} must be {chk.describe(default)}, got {_show(v)}")
    return cfg


def _show(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)


def resolve(raw: dict, cls) -> dict:
    """``raw`` merged with ``cls``'s defaults (unknown keys and wrong types refused), then :func:`validate`\\ d."""
    d = defaults(cls)
    for k, v in list(d.items()):
        if isinstance(v, dict) and v.get("__open__") is True:
            d[k] = None  # an open section: any mapping, passed on as given
    return validate(merge_defaults(raw, d), cls)


def undocumented(cls, where: str = "") -> list[str]:
    """The key paths of ``cls`` whose field has no doc."""
    out = []
    for f in _fields(cls):
        key = f"{where}.{f.name}" if where else f.name
        if not (f.metadata.get("doc") or "").strip():
            out.append(key)
        sec = f.metadata.get("section")
        if sec is not None and not f.metadata.get("open"):
            out += undocumented(sec, key)
    return out


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _default_text(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f"`{v}`" if v else "`''`"
    if isinstance(v, (list, tuple)):
        return "`[" + ", ".join(_default_text(x).strip("`") for x in v) + "]`"
    return f"`{v}`"


def _rows(cls, where: str = ""):
    for f in _fields(cls):
        key = f"{where}.{f.name}" if where else f.name
        sec = f.metadata.get("section")
        doc = f.metadata.get("doc", "")
        if sec is not None:
            if f.metadata.get("open"):
                yield key, "mapping", "", doc
            else:
                yield from _rows(sec, key)
            continue
        chk = f.metadata.get("check") or Check()
        default = f.default_factory() if f.default is dataclasses.MISSING else f.default
        yield key, chk.describe(default), _default_text(default), doc


def render_section(cls) -> str:
    """A markdown table of every leaf of ``cls``: key path, what it must be, default, doc."""
    lines = ["| key | must be | default | meaning |", "| --- | --- | --- | --- |"]
    for key, want, default, doc in _rows(cls):
        lines.append(f"| `{key}` | {_cell(want)} | {_cell(default)} | {_cell(doc)} |")
    return "\n".join(lines)


_BLOCK = re.compile(r"(<!-- settings: ([\w.:]+) -->\n)(.*?)(<!-- end settings -->)", re.S)


def load_declaration(ref: str):
    """``"module:attr"`` (attr default ``SETTINGS``) -> the section class; a function is called (lazy declarations
    of drivers whose checks need the library, which imports JAX)."""
    mod, _, attr = ref.partition(":")
    obj = getattr(importlib.import_module(mod), attr or "SETTINGS")
    return obj if isinstance(obj, type) else obj()


def render_docs(text: str) -> str:
    """``text`` (docs/configs.md) with every generated block refreshed from its module's ``SETTINGS``."""

    def block(m):
        note = (
            f"<!-- generated by `python -m sensorcal_jax.runs docs --write` from {m.group(2)}: "
            "edit the declaration, not this table -->\n"
        )
        return m.group(1) + note + render_section(load_declaration(m.group(2))) + "\n" + m.group(4)

    return _BLOCK.sub(block, text)


def docs_main(argv) -> int:
    """``docs [FILE] [--write | --check]``: print FILE (default docs/configs.md) with its tables regenerated,
    write it back, or exit 1 when it is out of date."""
    args = [a for a in argv if not a.startswith("--")]
    path = args[0] if args else os.path.join("docs", "configs.md")
    with open(path) as f:
        old = f.read()
    new = render_docs(old)
    if "--check" in argv:
        if new != old:
            print(f"{path} is out of date: run python -m sensorcal_jax.runs docs --write", file=sys.stderr)
            return 1
        return 0
    if "--write" in argv:
        if new != old:
            with open(path, "w") as f:
                f.write(new)
        return 0
    sys.stdout.write(new)
    return 0
