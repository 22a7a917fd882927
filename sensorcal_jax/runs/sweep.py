"""Sweep grammar: ``--set key=value`` overrides, the ``sweep:`` block of a config, its points and their seeds.

A config's ``sweep:`` mapping may hold, besides any keys the driver itself reads there (the ordering and
exploration drivers have their own ``sweep``), the engine's keys::

    sweep:
      grid: {algorithm.n_particles: [16, 32, 50], data.sensing_range: [null, 30]}   # product
      variants: [{algorithm.name: standard}, {algorithm.name: iterative}]           # crossed with the grid
      seeds: 20            # n derived seeds, or an explicit list of seeds used as they are
      common_seeds: false  # true: the same n derived seeds at every grid point (paired comparisons)

:func:`split_sweep` takes those keys out (the rest of ``sweep`` stays for the driver), :func:`expand` turns
them into :class:`Point`\\ s.  A derived seed comes from the config's ``seed`` (the sweep seed), the point's
overrides (unless ``common_seeds``) and the seed's index, through ``numpy.random.SeedSequence``: a point's
seed, and so its numbers, do not depend on which other points exist or run.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field

import numpy as np
import yaml

from .config import ConfigError

__all__ = [
    "ENGINE_KEYS",
    "Point",
    "parse_set",
    "set_dotted",
    "apply_overrides",
    "split_sweep",
    "expand",
    "derive_seed",
    "check_keys",
    "point_id",
]

ENGINE_KEYS = ("grid", "variants", "seeds", "common_seeds")


@dataclass(frozen=True)
class Point:
    """One resolved run of a sweep: the dotted overrides (grid then variant keys), the seed and its index."""

    overrides: dict
    seed: int
    seed_index: int
    id: str = field(default="")


def parse_set(text: str) -> tuple[str, object]:
    """``"a.b=VALUE"`` -> ``("a.b", value)``, VALUE read as YAML (``16`` int, ``1.5`` float, ``null``, ``[1, 2]``)."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected key=value (dotted key, YAML value), e.g. algorithm.n_particles=32")
    key, val = text.split("=", 1)
    key = key.strip()
    if not key or any(not p for p in key.split(".")):
        raise ConfigError(f"--set {text!r}: the key {key!r} is empty or has an empty part")
    try:
        value = yaml.safe_load(val) if val.strip() else None
    except yaml.YAMLError as e:
        raise ConfigError(f"--set {key}: the value {val!r} is not valid YAML ({str(e).splitlines()[0]})") from None
    return key, value


def _parts(key: str) -> list[str]:
    # under sweep.grid the rest of the key is one (dotted) grid key
    m = re.match(r"^sweep\.grid\.(.+)$", key)
    return ["sweep", "grid", m.group(1)] if m else key.split(".")


def set_dotted(raw: dict, key: str, value, where: str = "--set") -> None:
    """Set ``raw[a][b]... = value`` for ``key = "a.b..."``, creating mappings on the way; errors name the key."""
    parts = _parts(key)
    d = raw
    for i, p in enumerate(parts[:-1]):
        nxt = d.get(p)
        if nxt is None:
            nxt = d[p] = {}
        elif not isinstance(nxt, dict):
            raise ConfigError(f"{where} {key}: {'.'.join(parts[: i + 1])} is {nxt!r}, not a mapping")
        d = nxt
    d[parts[-1]] = copy.deepcopy(value)


def apply_overrides(raw: dict, overrides: dict, where: str = "sweep") -> dict:
    out = copy.deepcopy(raw)
    for k, v in overrides.items():
        set_dotted(out, k, v, where)
    return out


def split_sweep(raw: dict) -> tuple[dict, dict | None]:
    """(raw without the engine's sweep keys, those keys or None when the config has none)."""
    sw = raw.get("sweep")
    if not isinstance(sw, dict) or not any(k in sw for k in ENGINE_KEYS):
        return raw, None
    base = copy.deepcopy(raw)
    spec = {k: base["sweep"].pop(k) for k in ENGINE_KEYS if k in base["sweep"]}
    if not base["sweep"]:
        del base["sweep"]
    return base, spec


def _nonempty_list(v, where):
    if not isinstance(v, list) or not v:
        raise ConfigError(f"config: {where} must be a non-empty list, got {v!r}")


def _canon(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)


def derive_seed(sweep_seed: int, overrides: dict | None, index: int) -> int:
    """A seed in [0, 2**31) from the sweep seed, the point's overrides (None: shared) and the seed index."""
    words = [int(sweep_seed) % 2**64, int(index)]
    if overrides is not None:
        h = hashlib.sha256(_canon(overrides).encode()).digest()
        words += [int.from_bytes(h[i : i + 4], "little") for i in range(0, 16, 4)]
    return int(np.random.SeedSequence(words).generate_state(1, np.uint32)[0] >> 1)


_SAFE = re.compile(r"[^A-Za-z0-9_.+-]+")


def point_id(overrides: dict, seed: int) -> str:
    """The point's folder name: a readable slug of its values and seed, then a hash of both (stable, unique)."""
    h = hashlib.sha256(_canon({"overrides": overrides, "seed": seed}).encode()).hexdigest()[:10]
    slug = "_".join(f"{k.split('.')[-1]}-{_SAFE.sub('', str(v))[:16]}" for k, v in overrides.items())
    slug = (slug[:60] + "_" if slug else "") + f"s{seed}"
    return f"{slug}_{h}"


def expand(spec: dict, sweep_seed) -> list[Point]:
    """The points of a sweep spec, in order: grid (last key fastest), variants, then seeds."""
    unknown = sorted(set(spec) - set(ENGINE_KEYS))
    if unknown:
        raise ConfigError(f"config: sweep: unknown engine key(s) {unknown} (allowed: {list(ENGINE_KEYS)})")
    grid = spec.get("grid") or {}
    if not isinstance(grid, dict):
        raise ConfigError(f"config: sweep.grid must be a mapping of dotted keys to lists, got {grid!r}")
    for k, v in grid.items():
        if not isinstance(k, str) or not k or any(not p for p in k.split(".")):
            raise ConfigError(f"config: sweep.grid: {k!r} is not a dotted key")
        _nonempty_list(v, f"sweep.grid.{k}")
    variants = spec.get("variants", [{}])
    _nonempty_list(variants, "sweep.variants")
    for i, var in enumerate(variants):
        if not isinstance(var, dict):
            raise ConfigError(f"config: sweep.variants[{i}] must be a mapping of dotted keys to values, got {var!r}")
        both = sorted(set(var) & set(grid))
        if both:
            raise ConfigError(f"config: sweep.variants[{i}] sets {both}, which sweep.grid sweeps too")
    common = spec.get("common_seeds", False)
    if not isinstance(common, bool):
        raise ConfigError(f"config: sweep.common_seeds must be true or false, got {common!r}")
    seeds = spec.get("seeds", 1)
    explicit = isinstance(seeds, list)
    if explicit:
        _nonempty_list(seeds, "sweep.seeds")
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
            raise ConfigError(f"config: sweep.seeds must be a positive count or a list of integers >= 0, got {seeds!r}")
        if len(set(seeds)) != len(seeds):
            raise ConfigError(f"config: sweep.seeds lists a seed twice: {seeds!r}")
    elif isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ConfigError(f"config: sweep.seeds must be a positive count or a list of integers >= 0, got {seeds!r}")
    if isinstance(sweep_seed, bool) or not isinstance(sweep_seed, int):
        raise ConfigError(f"config: seed (the sweep seed) must be an integer, got {sweep_seed!r}")
    for k in list(grid) + [k for var in variants for k in var]:
        if k == "seed":
            raise ConfigError("config: sweep: the seed is set by sweep.seeds (a count or a list), not by grid/variants")
    keys = list(grid)
    points, seen = [], set()
    for combo in itertools.product(*(grid[k] for k in keys)):
        for var in variants:
            ov = dict(zip(keys, combo))
            ov.update(var)
            for i in range(len(seeds) if explicit else seeds):
                s = seeds[i] if explicit else derive_seed(sweep_seed, None if common else ov, i)
                pid = point_id(ov, s)
                if pid in seen:
                    raise ConfigError(
                        f"config: sweep: the point {ov} with seed {s} occurs twice "
                        "(a value listed twice in sweep.grid, or two equal sweep.variants)"
                    )
                seen.add(pid)
                points.append(Point(ov, s, i, pid))
    return points


def check_keys(points: list[Point], resolved_base: dict) -> None:
    """Every swept key must name a key of the resolved config (its default), else an error naming it."""
    for k in dict.fromkeys(k for p in points for k in p.overrides):
        d, parts = resolved_base, _parts(k)
        for i, p in enumerate(parts):
            if not isinstance(d, dict) or p not in d:
                here = ".".join(parts[:i]) or "top level"
                allowed = ", ".join(sorted(map(str, d))) if isinstance(d, dict) else f"{d!r} is not a mapping"
                raise ConfigError(f"config: sweep: unknown key {k!r} (allowed under {here}: {allowed})")
            d = d[p]
