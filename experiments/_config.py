"""Config loading for the experiment drivers: YAML in, validated nested dict out, unknown keys refused."""
from __future__ import annotations

import copy
import os

import yaml

__all__ = ["load_config", "merge_defaults", "ConfigError"]


class ConfigError(ValueError):
    pass


def load_config(path: str | os.PathLike) -> dict:
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ConfigError(f"config file {path!r} does not exist")
    with open(path) as f:
        try:
            cfg = yaml.safe_load(f)
        except yaml.YAMLError as e:
            raise ConfigError(f"config file {path!r} is not valid YAML: {e}") from None
    if cfg is None:
        cfg = {}
    if not isinstance(cfg, dict):
        raise ConfigError(f"config file {path!r}: top level must be a mapping, got {type(cfg).__name__}")
    return cfg


def merge_defaults(cfg: dict, defaults: dict, where: str = "") -> dict:
    """Recursively fill ``cfg`` from ``defaults``; any key not in ``defaults`` is an error.

    A default of ``None`` or a leaf accepts any value; a dict default requires a dict
    (or None, meaning "use the defaults").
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
            out[k] = copy.deepcopy(v)
    return out
