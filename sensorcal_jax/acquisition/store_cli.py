"""The read-only commands on an event database (``python -m sensorcal_jax.acquisition.server status | export |
tail``): they open the store, not the server (:mod:`sensorcal_jax.acquisition.server` builds the command line)."""

from __future__ import annotations

import json
import threading
import time

from .cmdline import stop_on_signals
from .events_format import format_row
from .store import export_csv, iter_events, open_readonly, status_report

__all__ = ["cmd_status", "cmd_export", "cmd_tail"]


def _fmt_t(t):
    return "-" if t is None else time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(float(t)))


def cmd_status(a) -> int:
    rep = status_report(a.db)
    if a.json:
        print(json.dumps(rep, indent=2))
        return 0
    s = rep["server"]
    state = "running" if s["running"] else "not running"
    hb = s["heartbeat_age_s"]
    print(f"server: {state} (pid {s['pid']}, {s['address']}, heartbeat {'-' if hb is None else f'{hb:.1f} s ago'})")
    print(f"events: {rep['n_events']} stored, {rep['n_refused']} refused (not stored)")
    print("clients (events stored and refused; connections rejected, e.g. a wrong token):")
    for c in rep["clients"]:
        print(
            f"  {c['client_id']:<24} {'connected' if c['connected'] else 'offline':<10} "
            f"events {c['n_events']:<8} refused {c['n_refused']:<8} rejected {c['n_rejected']:<4} "
            f"last seen {_fmt_t(c['last_seen'])} ({c['peer']})"
        )
        if c["last_refusal"]:
            print(f"  {'':<24} last refused: {c['last_refusal']}")
    print("sensors:")
    for r in rep["sensors"]:
        print(f"  {r['sensor']:<24} events {r['n_events']:<8} last {_fmt_t(r['last_seen'])}")
    return 0


def cmd_export(a) -> int:
    n = export_csv(a.db, a.out, since=a.since, until=a.until)
    print(f"wrote {n} events to {a.out}")
    return 0


def cmd_tail(a) -> int:
    db = open_readonly(a.db)
    stop = threading.Event()
    try:
        last = db.execute("SELECT coalesce(max(id), 0) FROM events").fetchone()[0]
        last = max(0, last - a.lines)
        t_end = None if a.duration is None else time.time() + a.duration
        with stop_on_signals(stop.set):
            while True:
                for ev in iter_events(db, after_id=last):
                    print(f"{format_row(ev.t, ev.sensor)},{ev.seq},{ev.client}", flush=True)
                    last = ev.id
                if not a.follow or (t_end is not None and time.time() > t_end) or stop.wait(a.interval):
                    return 0
    except KeyboardInterrupt:
        return 0
    finally:
        db.close()
