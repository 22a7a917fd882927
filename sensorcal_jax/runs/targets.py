"""Targets as data: a config's ``targets:`` list, checked against a run's numbers by one function.

A target is a mapping::

    {metric: rmse_over_crlb, max: 1.15}                     # pass when value <= 1.15
    {metric: coverage_90, between: [0.85, 0.95]}            # lo <= value <= hi
    {name: worst_lt5_vs_exact_sampler, metric: worst_lt5_fraction, min: {metric: exact_bound}}

``metric`` is a dotted key into the numbers (a driver's aggregate, plus whatever it derives for its targets);
exactly one of ``max`` (<=), ``min`` (>=), ``lt`` (<), ``gt`` (>), ``equals`` (==) or ``between`` ([lo, hi])
gives the bound: a number, or ``{metric: KEY}`` for a number the run computes (``{metric: A, sd: B, k: K}``:
A minus K times B).  Optional: ``name`` (the check's
key in ``summary.json``'s ``checks``, default the metric), ``target`` (the text shown beside the value, a format
string over the numbers and ``bound``; default ``"<op> <bound>"``), ``value`` (a metric shown as the value instead,
e.g. a per-algorithm mapping), ``unavailable`` (the target text when a ``{metric: ...}`` bound is missing: the
check then fails instead of being skipped), ``extra`` (``{field: metric}`` shown in the check too, e.g. the
per-trial values), ``if_missing`` (``{target: TEXT, missing: WHY}``: a check that fails when the metric is missing).
A target whose metric the run did not produce is left out otherwise.
:func:`check_targets` returns ``{name: {"value", "target", "pass"}}`` in the targets' order.
"""

from __future__ import annotations

import math
import operator

from .config import ConfigError

__all__ = ["OPS", "check_targets", "validate_targets", "split_listed"]

OPS = {
    "max": ("<=", operator.le),
    "min": (">=", operator.ge),
    "lt": ("<", operator.lt),
    "gt": (">", operator.gt),
    "equals": ("==", operator.eq),
    "between": ("in", None),
}
_KEYS = {"name", "metric", "target", "value", "unavailable", "extra", "if_missing", *OPS}
_MISSING = object()


def _lookup(values, key):
    """``values[key]``, else a dotted walk: ``a.b.c`` is ``values[p][rest]`` for a key ``p`` that is a prefix of it
    (keys may hold dots themselves, e.g. ``weighted_ge_dst_x1.5``)."""
    if not isinstance(values, dict):
        return _MISSING
    if key in values:
        return values[key]
    for i in range(len(key)):
        if key[i] == "." and key[:i] in values:
            v = _lookup(values[key[:i]], key[i + 1 :])
            if v is not _MISSING:
                return v
    return _MISSING


def validate_targets(targets, where: str = "targets") -> list[dict]:
    """``targets`` checked as a list of target mappings (ConfigError naming ``where[i]``); returned as given."""
    if not isinstance(targets, list):
        raise ConfigError(f"config: {where} must be a list of targets ({{metric: KEY, max: NUMBER}}, ...)")
    for i, t in enumerate(targets):
        at = f"{where}[{i}]"
        if not isinstance(t, dict):
            raise ConfigError(f"config: {at} must be a mapping like {{metric: KEY, max: NUMBER}}, got {t!r}")
        unknown = sorted(set(t) - _KEYS)
        if unknown:
            raise ConfigError(f"config: {at}: unknown key(s) {unknown} (allowed: {sorted(_KEYS)})")
        if not isinstance(t.get("metric"), str) or not t["metric"]:
            raise ConfigError(f"config: {at}.metric must be the dotted key of a number the run reports")
        ops = [k for k in OPS if k in t]
        if len(ops) != 1:
            raise ConfigError(f"config: {at} must give exactly one of {list(OPS)}, got {ops or 'none'}")
        b = t[ops[0]]
        if ops[0] == "between":
            if not (isinstance(b, list) and len(b) == 2 and all(_is_number(x) for x in b) and b[0] <= b[1]):
                raise ConfigError(f"config: {at}.between must be [lo, hi] with lo <= hi, got {b!r}")
        elif not (_is_number(b) or isinstance(b, bool) or (isinstance(b, dict) and isinstance(b.get("metric"), str))):
            raise ConfigError(f"config: {at}.{ops[0]} must be a number or {{metric: KEY}}, got {b!r}")
    return targets


def split_listed(raw: dict) -> tuple[dict, list | None]:
    """(``raw`` without ``targets`` when that is a list of targets, the checked list or None): a driver whose
    ``targets:`` section holds named thresholds takes target data in its place."""
    if not isinstance(raw.get("targets"), list):
        return raw, None
    raw = dict(raw)
    return raw, validate_targets(raw.pop("targets"))


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _bound(values, b: dict):
    """``{metric: A}`` -> the run's A; ``{metric: A, sd: B, k: K}`` -> A - K * B (missing: _MISSING)."""
    a = _lookup(values, b["metric"])
    if a is _MISSING or "sd" not in b:
        return a
    sd = _lookup(values, b["sd"])
    return _MISSING if sd is _MISSING else a - b.get("k", 1) * sd


def check_targets(targets, values: dict) -> dict:
    """Every target whose metric is in ``values``, checked: ``{name: {"value", "target", "pass"}}`` (NaN fails)."""
    checks = {}
    for t in targets or []:
        name = t.get("name") or t["metric"]
        v = _lookup(values, t["metric"])
        if v is _MISSING:
            if t.get("if_missing"):  # a check the run should have produced numbers for: failed, saying why
                m = t["if_missing"]
                checks[name] = {"value": float("nan"), "target": m.get("target", ""), "pass": False}
                checks[name].update({k: x for k, x in m.items() if k != "target"})
            continue
        op = next(k for k in OPS if k in t)
        sym, fn = OPS[op]
        bound = t[op]
        shown = _lookup(values, t["value"]) if t.get("value") else v
        if isinstance(bound, dict):
            bound = _bound(values, bound)
            if bound is _MISSING:
                checks[name] = {
                    "value": shown,
                    "target": t.get("unavailable", f"{sym} {t[op]['metric']}"),
                    "pass": False,
                }
                continue
        if op == "between":
            lo, hi = bound
            ok = lo <= v <= hi
            text = f"in [{lo}, {hi}]"
        else:
            ok = fn(v, bound)
            text = f"{sym} {bound}"
        if t.get("target"):
            text = t["target"].format(**{k: x for k, x in values.items() if isinstance(k, str)}, bound=bound)
        extra = {k: _lookup(values, m) for k, m in (t.get("extra") or {}).items()}
        checks[name] = {"value": shown, **{k: x for k, x in extra.items() if x is not _MISSING}}
        checks[name].update(target=text, **{"pass": bool(ok)})
    return checks
