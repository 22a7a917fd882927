"""The sink of an acquisition program, from its command line: ``--server``, ``--events-csv``, ``--outbox``.

:func:`add_sink_args` adds the options, :func:`open_sink` opens what they ask for: ``--server`` gives an
:class:`~sensorcal_jax.acquisition.client.EventClient` (durable with ``--outbox``), ``--events-csv`` a
:class:`~sensorcal_jax.acquisition.sink.CsvSink`, both a tee.  Not in :mod:`.cmdline`, which the client's own
program imports: the client would then import itself through it.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from .client import EventClient
from .cmdline import add_token_args, load_token, log, server_address
from .sink import CsvSink, TeeSink

__all__ = ["add_sink_args", "open_sink", "sink_error"]


def add_sink_args(parser: argparse.ArgumentParser, csv_help: str) -> None:
    parser.add_argument("--server", type=server_address, metavar="HOST:PORT", help="event server to send events to")
    add_token_args(parser, "file holding the server token")
    parser.add_argument("--outbox", metavar="PATH", help="durable outbox file of the event client (with --server)")
    parser.add_argument("--events-csv", metavar="PATH", help=csv_help)


def open_sink(
    args: argparse.Namespace,
    client_id: str,
    default: Callable[[], object] | None = None,
    on_fatal: Callable[[BaseException], None] | None = None,
):
    """The sink ``args`` ask for (:func:`add_sink_args`): an EventClient for ``--server`` (``on_fatal``: its
    ``on_fatal``, e.g. the program's stop; then :func:`sink_error` says why), a CsvSink for ``--events-csv``,
    a TeeSink for both, ``default()`` for neither (ValueError without a default).  The caller closes it."""
    if args.server is None and args.events_csv is None and default is None:
        raise ValueError("give --server HOST:PORT, --events-csv PATH, or both")
    sinks: list = []
    try:
        if args.server is not None:
            token = load_token(args.token, args.token_file)
            if args.outbox is None:
                log.warning("no --outbox: events not yet acknowledged are lost if this process dies")
            host, port = args.server
            sinks.append(
                EventClient(host, port, client_id=client_id, token=token, outbox=args.outbox, on_fatal=on_fatal)
            )
        elif args.outbox is not None:
            log.warning("--outbox is ignored without --server")
        if args.events_csv is not None:
            sinks.append(CsvSink(args.events_csv))
    except BaseException:
        for s in sinks:
            s.close()
        raise
    if not sinks:
        return default()
    return sinks[0] if len(sinks) == 1 else TeeSink(sinks)


def sink_error(sink) -> str | None:
    """The fatal error of the EventClient in ``sink`` (itself or in a tee), with where its unsent events are
    (``server ... rejected client ...: wrong token; 3 events not acknowledged, kept in the outbox X``); else None."""
    for s in getattr(sink, "sinks", [sink]):
        if isinstance(s, EventClient) and s.error is not None:
            return f"{s.error}; {s.unsent()}"
    return None
