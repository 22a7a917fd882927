"""What happened to the events an :class:`~sensorcal_jax.acquisition.client.EventClient` was given, in words:
the summary the client's program prints (stored, refused with the server's reasons, pending and where)."""

from __future__ import annotations

import time

__all__ = ["delivery_report", "format_utc"]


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
