"""The command line of the base-station reader (``python -m sensorcal_jax.acquisition.serial``).

Server address, token, sinks and signals follow :mod:`sensorcal_jax.acquisition.cmdline`;
without ``--server`` or ``--events-csv`` the rows go to stdout.  SIGINT or SIGTERM stops
the reader cleanly and prints its counters.  A port that never opens (no device there) is
an error after ``--open-retries`` tries (default 3, about 3.5 s); ``--wait-for-device``
waits for it.  A wrong token stops the reader with the server's refusal (exit 2).
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading

from ..cmdline import ArgumentParser, add_log_level, run_program, stop_on_signals
from ..sink import CsvSink, validate_sensor_label
from ..sink_cli import add_sink_args, open_sink, sink_error
from .framing import DEFAULT_AM_TYPE, DEFAULT_BAUDRATE
from .reader import PortUnavailable, SerialReader

__all__ = ["build_arg_parser", "main"]

log = logging.getLogger("sensorcal_jax.acquisition.serial")


def _uint8(text: str) -> int:
    v = int(text, 0)
    if not 0 <= v <= 255:
        raise argparse.ArgumentTypeError(f"AM type must be in 0..255, got {text!r}")
    return v


def _node_list(text: str) -> frozenset[int]:
    try:
        nodes = frozenset(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--allowed-nodes must be comma-separated ids, got {text!r}") from None
    if not nodes or min(nodes) < 0:
        raise argparse.ArgumentTypeError(f"--allowed-nodes must be non-negative ids, got {text!r}")
    return nodes


def build_arg_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="python -m sensorcal_jax.acquisition.serial",
        description="Read detection events from a base-station mote on a serial port "
        "(TinyOS 2.x serial frames or text lines) and send them to the event server "
        "or append them to an events CSV.",
    )
    p.add_argument("port", help="serial device or pyserial URL (/dev/ttyUSB0, /dev/pts/3, loop://)")
    p.add_argument("--baud", type=int, default=DEFAULT_BAUDRATE, help="baud rate (default 57600, MIB510)")
    p.add_argument("--protocol", choices=("tinyos", "text"), default="tinyos", help="wire protocol (default tinyos)")
    p.add_argument("--prefix", default="mote-", help="sensor label prefix (default 'mote-')")
    p.add_argument(
        "--am-type", type=_uint8, default=DEFAULT_AM_TYPE, help="AM type of detection messages (default 0x93)"
    )
    p.add_argument(
        "--allowed-nodes",
        type=_node_list,
        default=None,
        help="comma-separated node ids to accept (others are counted and dropped)",
    )
    add_sink_args(p, "append 'time,sensor' rows to PATH (offline mode; with --server, both; neither: rows to stdout)")
    p.add_argument("--client-id", default="basestation", help="client id at the server (default basestation)")
    p.add_argument(
        "--stats-interval", type=float, default=60.0, help="log the counters every N seconds (0: never; default 60)"
    )
    p.add_argument("--duration", type=float, default=None, help="stop after N seconds")
    p.add_argument("--max-events", type=int, default=None, help="stop after N submitted events")
    p.add_argument("--reopen-max", type=float, default=30.0, help="cap of the reopen backoff in seconds (default 30)")
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--open-retries",
        type=int,
        default=3,
        metavar="N",
        help="a port that does not open is retried N times with the backoff, then an error (default 3: about 3.5 s)",
    )
    g.add_argument(
        "--wait-for-device",
        action="store_true",
        help="wait however long it takes for a device that is not there yet (no --open-retries bound)",
    )
    add_log_level(p)
    return p


def _check(args: argparse.Namespace) -> None:
    for name in ("stats_interval", "max_events", "duration", "open_retries"):
        v = getattr(args, name)
        if v is not None and v < 0:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {v!r}")
    try:
        validate_sensor_label(args.client_id)
    except ValueError as exc:
        raise ValueError(f"--client-id: {exc}") from None


def _run(args: argparse.Namespace) -> int:
    _check(args)
    stop = threading.Event()
    sink = open_sink(args, args.client_id, default=lambda: CsvSink(sys.stdout), on_fatal=lambda e: stop.set())
    try:
        reader = SerialReader(
            args.port,
            args.baud,
            args.protocol,
            sink,
            prefix=args.prefix,
            am_type=args.am_type,
            allowed_nodes=args.allowed_nodes,
            reopen_max=max(args.reopen_max, 0.5),
            stats_interval=args.stats_interval or None,
            open_retries=None if args.wait_for_device else args.open_retries,
        )
    except BaseException:
        sink.close()
        raise
    try:
        with stop_on_signals(stop.set):
            reader.run(stop_event=stop, max_events=args.max_events, duration=args.duration)
    except KeyboardInterrupt:
        pass
    except ValueError as exc:  # a configuration error reported by pyserial
        raise ValueError(f"{args.port}: {exc}") from None
    except PortUnavailable as exc:
        raise PortUnavailable(f"{exc} (--wait-for-device waits for it)") from None
    finally:
        reader.close()
        try:
            sink.close()
        except Exception as exc:
            log.warning("closing sink: %s", exc)
        print(f"serial reader stats: {reader.stats.summary()}", file=sys.stderr, flush=True)
    error = sink_error(sink)  # a wrong token stopped the reader
    if error is not None:
        raise ValueError(error)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_program(build_arg_parser(), _run, argv)
