"""What the acquisition programs share on the command line (server, client, serial, camera).

- :class:`ArgumentParser`: a usage error is one ``error: ...`` line on stderr, exit 2;
  :func:`run_main` does the same for a ValueError or OSError the program raises.
- ``--server HOST:PORT`` (:func:`parse_server`; ``[::1]:5050`` for IPv6).
- The token, one rule for every program (:func:`load_token`): ``--token`` or
  ``--token-file`` (not both), else ``$SENSORCAL_TOKEN``; the server alone then
  falls back to ``<db>.token``, created (random, mode 0600) when missing, once it listens
  (:func:`resolve_token`, :func:`write_new_token`).  A token
  file that is missing, unreadable or empty, and a token that is not 1-256
  printable characters without whitespace, is an error naming where it came from.
- The sink options (``--server``, ``--events-csv``, ``--outbox``) are :mod:`.sink_cli`'s: they open an
  :class:`~sensorcal_jax.acquisition.client.EventClient`, whose own program uses this module.
- Signals (:func:`stop_on_signals`): SIGINT or SIGTERM asks for a clean shutdown
  (finish, close the sinks, print the summary); a second SIGINT interrupts at once.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import secrets
import signal
import sys
import threading
from collections.abc import Callable, Iterator

from .protocol import validate_token

__all__ = [
    "ENV_TOKEN",
    "ArgumentParser",
    "parse_server",
    "server_address",
    "add_token_args",
    "load_token",
    "resolve_token",
    "write_new_token",
    "stop_on_signals",
    "add_log_level",
    "setup_logging",
    "run_main",
    "run_program",
]

log = logging.getLogger("sensorcal_jax.acquisition")

ENV_TOKEN = "SENSORCAL_TOKEN"
EXIT_USAGE = 2


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose usage errors are one line, ``error: <what> (see <prog> --help)``, exit 2."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"error: {message} (see {self.prog} --help)\n")


def run_main(fn: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    """``fn(args)``, with a ValueError or OSError reported as one ``error:`` line, exit 2."""
    try:
        return fn(args)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        return EXIT_USAGE


def run_program(parser: argparse.ArgumentParser, fn: Callable[[argparse.Namespace], int], argv=None) -> int:
    """Parse ``argv``, set up logging from ``--log-level`` (:func:`add_log_level`), then
    :func:`run_main`."""
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    return run_main(fn, args)


# --- the server address ------------------------------------------------------------------
def parse_server(text: str) -> tuple[str, int]:
    """``"HOST:PORT"`` (or ``"[v6]:PORT"``) as ``(host, port)``; ValueError otherwise."""
    host, sep, port = str(text).strip().rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not sep or not host or not (port.isascii() and port.isdigit()) or not 0 < int(port) < 65536:
        raise ValueError(f"--server must be HOST:PORT with a port in 1..65535, got {text!r}")
    return host, int(port)


def server_address(text: str) -> tuple[str, int]:
    """:func:`parse_server` as an argparse ``type``."""
    try:
        return parse_server(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


# --- the token ---------------------------------------------------------------------------
def add_token_args(parser: argparse.ArgumentParser, file_help: str = "file holding the shared secret") -> None:
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--token", help=f"shared secret (visible in ps; prefer --token-file or ${ENV_TOKEN})")
    g.add_argument("--token-file", metavar="PATH", help=file_help)


def _read_token_file(path: str) -> str:
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except FileNotFoundError:
        raise ValueError(f"token file {path!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"token file {path!r} cannot be read: {e}") from None
    token = text.strip()
    if not token:
        raise ValueError(f"token file {path!r} is empty")
    return validate_token(token, f"the token in {path!r}")


def write_new_token(path: str, token: str) -> None:
    """Write a new token file (mode 0600; an existing one is an error) and say so on stderr."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    print(f"created a new token in {path} (give it to the clients with --token-file)", file=sys.stderr)


def resolve_token(
    token: str | None = None, token_file: str | None = None, env: str = ENV_TOKEN, beside: str | None = None
) -> tuple[str, str | None]:
    """``(token, new_file)``: the token of :func:`load_token`, and where it is a new one for
    ``<beside>.token`` the path to write it to (:func:`write_new_token`) once it is needed (the
    server writes it once it listens, so a server that cannot start leaves no token file); else None."""
    if token is not None and token_file is not None:
        raise ValueError("give --token or --token-file, not both")
    if token is not None:
        return validate_token(token, "--token"), None
    if token_file is not None:
        return _read_token_file(os.fspath(token_file)), None
    value = os.environ.get(env, "").strip()
    if value:
        return validate_token(value, f"${env}"), None
    if beside is not None:
        path = os.fspath(beside) + ".token"
        if os.path.exists(path):
            return _read_token_file(path), None
        return secrets.token_urlsafe(24), path
    raise ValueError(f"no token: give --token, --token-file or set ${env}")


def load_token(
    token: str | None = None, token_file: str | None = None, env: str = ENV_TOKEN, create_beside: str | None = None
) -> str:
    """The shared secret: ``token``, else ``token_file``, else ``$SENSORCAL_TOKEN``; with
    ``create_beside`` (the server's database path), else ``<db>.token``, created when missing.

    ValueError naming the source: both ``token`` and ``token_file``, a token file that is
    missing, unreadable or empty, a token the protocol cannot carry, or no token at all.
    """
    value, new_file = resolve_token(token, token_file, env, beside=create_beside)
    if new_file is not None:
        write_new_token(new_file, value)
    return value


# --- signals and logging -----------------------------------------------------------------
@contextlib.contextmanager
def stop_on_signals(on_stop: Callable[[], None]) -> Iterator[None]:
    """While inside, SIGINT and SIGTERM call ``on_stop()`` (a clean shutdown); after the
    first, SIGINT raises KeyboardInterrupt.  The old handlers come back on exit; outside
    the main thread nothing is installed."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        signal.signal(signal.SIGINT, signal.default_int_handler)
        on_stop()

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def add_log_level(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--log-level",
        default="INFO",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        type=str.upper,
        help="logging level (default INFO)",
    )


def setup_logging(level: str | int) -> None:
    logging.basicConfig(
        level=getattr(logging, level) if isinstance(level, str) else level,
        stream=sys.stderr,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
