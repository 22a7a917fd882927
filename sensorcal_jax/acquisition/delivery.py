"""What happened to the events an :class:`~sensorcal_jax.acquisition.client.EventClient` was given, in words:
the summary the client's program prints (stored, refused with the server's reasons, pending and where)."""

from __future__ import annotations

import re
import time

__all__ = ["delivery_report", "format_utc", "count_refusal", "in_words"]

_QUOTED = re.compile(r"'[^']*'")  # the values in a server's reason: masked to group the refusals


def count_refusal(refusals: dict, reason: str, t: float) -> bool:
    """Count an event of time ``t`` refused for ``reason`` in ``refusals`` (reason with its quoted values
    masked -> ``n``, ``example`` (the first reason in full), ``t_min``, ``t_max``); True for a new reason."""
    key = _QUOTED.sub("'...'", reason)
    r = refusals.get(key)
    if r is None:
        r = refusals[key] = dict(n=0, example=reason, t_min=t, t_max=t)
    r["n"] += 1
    r["t_min"], r["t_max"] = min(r["t_min"], t), max(r["t_max"], t)
    return r["n"] == 1


def in_words(e: OSError) -> str:
    """An OSError in words: ``connection refused``, ``timed out``, ``name or service not known``."""
    text = e.strerror if isinstance(e.strerror, str) and e.strerror else str(e) or type(e).__name__
    return text[:1].lower() + text[1:]


def format_utc(t: float) -> str:
    """``t`` (seconds since the Unix epoch) as ``YYYY-MM-DD HH:MM:SS UTC``; the number where there is no date."""
    try:
        return time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(t))
    except (OverflowError, OSError, ValueError):
        return f"{t!r} s"


def delivery_report(client, source: str, n_rows: int, n_submitted: int, timeout: float) -> list[str]:
    """The summary lines: ``SOURCE: N events; stored A, refused R, pending P (server HOST:PORT)``, then one
    line per reason of refusal (its count, the server's words for the first, the times of those events) and
    one for the pending events (kept in the outbox, or not kept)."""
    st = client.stats
    n = n_submitted + st["resumed"]
    what = f"{n} events" if not st["resumed"] else f"{n} events ({st['resumed']} from the outbox's earlier run)"
    if n_submitted < n_rows:
        what += f", stopped after {n_submitted} of {n_rows} rows"
    lines = [
        f"{source}: {what}; stored {st['acked']}, refused {st['refused']}, pending {client.pending} "
        f"(server {client.host}:{client.port})"
    ]
    for r in client.refusals.values():
        times = format_utc(r["t_min"]) + ("" if r["t_max"] == r["t_min"] else f" to {format_utc(r['t_max'])}")
        lines.append(f"  refused {r['n']}: {r['example']} (event times {times})")
    if client.pending:
        path = client.outbox.path
        where = (
            f"kept in the outbox {path} (the next run with --outbox {path} sends them)"
            if path
            else "not kept (no --outbox)"
        )
        lines.append(f"  pending {client.pending}: not acknowledged within --timeout {timeout:g} s, {where}")
    return lines
