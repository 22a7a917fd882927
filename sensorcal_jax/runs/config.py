"""Config loading: YAML in, validated nested dict out, unknown keys refused; the JSON encoder of summaries.

The first module of :mod:`sensorcal_jax.runs` (it imports none of the others): ``config -> sweep -> store ->
folder -> executors -> cli``.
"""

from __future__ import annotations

import copy
import math
import os

import yaml

__all__ = [
    "load_config",
    "run_folder",
    "check_seed",
    "merge_defaults",
    "check_type",
    "ConfigError",
    "json_default",
    "enable_compile_cache",
    "print_aggregate",
    "print_checks",
]


class ConfigError(ValueError):
    pass


def load_config(path: str | os.PathLike) -> dict:
    """The config file ``path`` as a dict.  Refused with a ConfigError naming the file: a missing file, invalid
    YAML, an empty file (or one of comments only: it would silently be a full default run), a top level that is
    not a mapping, and a key given twice in one mapping (YAML would keep the last; the error names the key path
    and both lines)."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ConfigError(f"config file {path!r} does not exist")
    with open(path) as f:
        text = f.read()
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is not None:
            _refuse_duplicate_keys(node, path)
            cfg = loader.construct_document(node)
        else:
            cfg = None
    except yaml.YAMLError as e:
        raise ConfigError(f"config file {path!r} is not valid YAML: {e}") from None
    finally:
        loader.dispose()
    if cfg is None:
        raise ConfigError(
            f"config file {path!r} is empty (no keys): a config names at least what it changes from the defaults; "
            "copy the driver's configs/<driver>/default.yaml to start from the default run"
        )
    if not isinstance(cfg, dict):
        raise ConfigError(f"config file {path!r}: top level must be a mapping, got {type(cfg).__name__}")
    return cfg


def _refuse_duplicate_keys(node, path: str, where: str = "") -> None:
    """ConfigError for the first mapping key given twice under ``node`` (the YAML node tree, before construction)."""
    if isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _refuse_duplicate_keys(item, path, f"{where}[{i}]")
        return
    if not isinstance(node, yaml.MappingNode):
        return
    seen = {}
    for key_node, value_node in node.value:
        key = key_node.value if isinstance(key_node, yaml.ScalarNode) else None
        dotted = f"{where}.{key}" if where else str(key)
        line = key_node.start_mark.line + 1
        if key is not None:
            if key in seen and key != "<<":
                raise ConfigError(
                    f"config file {path!r} line {line}: the key {dotted!r} is given twice (first on line "
                    f"{seen[key]}); YAML would silently keep the last: remove one"
                )
            seen[key] = line
        _refuse_duplicate_keys(value_node, path, dotted)


_NAME_HINT = "a folder name under runs/, e.g. pslp-default or ch6/fig6_3"


def run_folder(name, out: str | None = None, where: str = "config: name") -> str:
    """The run's folder: ``out`` when given, else ``runs/<name>``.  The name must stay inside ``runs/`` whichever
    is used (a relative path without ``..``, not absolute, not empty), so a config cannot write elsewhere; a
    ConfigError naming the key otherwise."""
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"{where} must be {_NAME_HINT}, got {name!r}")
    norm = os.path.normpath(name)
    parts = name.replace("\\", "/").split("/")
    if os.path.isabs(name) or ".." in parts or norm in (".", "") or norm.startswith(".."):
        raise ConfigError(f"{where} {name!r} would leave runs/: it must be {_NAME_HINT} (no '..', not absolute)")
    return out or os.path.join("runs", norm)


def check_seed(cfg: dict, where: str = "config: seed") -> None:
    """A resolved config's top-level ``seed`` must be null or an integer >= 0 (NumPy's generators take no
    negative seed; without this check the first generator to get it names some other key)."""
    seed = cfg.get("seed")
    if seed is not None and not isinstance(seed, bool) and isinstance(seed, int) and seed < 0:
        raise ConfigError(f"{where} must be an integer >= 0, got {seed}")


def merge_defaults(cfg: dict, defaults: dict, where: str = "") -> dict:
    """Recursively fill ``cfg`` from ``defaults``; any key not in ``defaults`` is an error.

    A dict default requires a dict (or None, meaning "use the defaults").  A leaf's value must
    have its default's type (:func:`check_type`): a boolean default takes true/false only, an
    integer default an integer (not a boolean, not a float), a float default any number (not a
    boolean), a string default a string, a list default a list; null is passed on (the driver
    decides what null means) and a default of ``None`` accepts any value.  Messages name the key.
    """
    out = copy.deepcopy(defaults)
    if cfg is None:
        return out
    if not isinstance(cfg, dict):
        raise ConfigError(f"config: {where or 'top level'} must be a mapping, got {cfg!r}")
    for k, v in cfg.items():
        key = f"{where}.{k}" if where else str(k)
        if k not in defaults:
            allowed = ", ".join(sorted(map(str, defaults)))
            raise ConfigError(f"config: unknown key {key!r} (allowed here: {allowed})")
        d = defaults[k]
        if isinstance(d, dict) and d.get("__open__") is not True:
            out[k] = merge_defaults(v, d, key)
        else:
            check_type(key, v, d)
            out[k] = copy.deepcopy(v)
    return out


def _kind(v) -> str:
    if isinstance(v, bool):
        return "true/false"
    if isinstance(v, str):
        return f"text {v!r}"
    return type(v).__name__


def check_type(key: str, value, default) -> None:
    """ConfigError naming ``key`` when ``value`` is not of ``default``'s kind (see :func:`merge_defaults`)."""
    if value is None or default is None:
        return
    hint = ""
    if isinstance(value, str):
        try:
            float(value)
            hint = " (quoted, or YAML read it as text: write 1.0e+3, not 1e3)"
        except ValueError:
            pass
    if isinstance(default, bool):
        ok, want = isinstance(value, bool), "true or false"
    elif isinstance(default, int):
        ok, want = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif isinstance(default, float):
        ok, want = isinstance(value, (int, float)) and not isinstance(value, bool), "a number"
    elif isinstance(default, str):
        ok, want = isinstance(value, str), "a string"
    elif isinstance(default, (list, tuple)):
        ok, want = isinstance(value, (list, tuple)), "a list"
    else:
        return
    if not ok:
        raise ConfigError(f"config: {key} must be {want}, got {_kind(value)}{hint}")


def json_default(o):
    """``json.dump(..., default=json_default)`` for the NumPy scalars and arrays in summaries."""
    import numpy as np  # deferred: json_default is used without NumPy loaded too; NumPy only for its scalars

    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, tuple):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def enable_compile_cache():
    """JAX's persistent compile cache in ~/.cache/sensorcal_jax/jax (``SENSORCAL_NO_JAX_CACHE=1`` disables)."""
    if os.environ.get("SENSORCAL_NO_JAX_CACHE"):
        return
    import jax  # deferred: the framework stays JAX-free until a driver asks for the compile cache

    path = os.environ.get("SENSORCAL_JAX_CACHE", os.path.expanduser("~/.cache/sensorcal_jax/jax"))
    try:
        os.makedirs(path, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # the many small ones add up
    except Exception:  # an unwritable home must not stop a run
        pass


def print_aggregate(agg: dict, keys, width: int = 24):
    """One ``key = value`` line per aggregate figure present (None and NaN skipped)."""
    for k in keys:
        v = agg.get(k)
        if v is not None and not (isinstance(v, float) and math.isnan(v)):
            print(f"  {k:>{width}s} = {v:.4g}")


def print_checks(checks: dict | None, indent: str = "  "):
    """One line per target check; a check marked not reproduced carries its reading."""
    for k, c in (checks or {}).items():
        note = "" if "reading" not in c else f" -- thesis target reported as not reproduced: {c['reading']}"
        print(f"{indent}check {k}: {'PASS' if c['pass'] else 'FAIL'} ({c['value']}, target {c['target']}){note}")
