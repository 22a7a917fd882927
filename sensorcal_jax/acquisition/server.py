"""The central event server (thesis Ch.3 §5.1): sensors connect over TCP, every
detection is time-stamped on receipt and stored durably before it is acknowledged.

Run it::

    python -m sensorcal_jax.acquisition.server serve --db events.db [--port 5050]
    python -m sensorcal_jax.acquisition.server status --db events.db
    python -m sensorcal_jax.acquisition.server export --db events.db --out events.csv
    python -m sensorcal_jax.acquisition.server tail --db events.db

The wire protocol is in :mod:`sensorcal_jax.acquisition.protocol`, the storage in
:mod:`sensorcal_jax.acquisition.store`.  Design:

- asyncio handles the connections (one task per client); a single writer thread
  owns the SQLite file and commits whatever events are waiting in one transaction
  (group commit: one fsync for many events), then the acknowledgements go out.
  ``ACK`` therefore always follows a completed ``COMMIT`` with ``synchronous=FULL``.
- Authentication: the first line must be ``HELLO <client_id> <token>`` within
  ``hello_timeout`` seconds, the token compared in constant time; otherwise
  ``ERR auth`` and the connection is closed with nothing stored.
- Bad input: a malformed line gets ``ERR <code>`` and the connection stays open
  (after ``max_errors`` of them it is closed); a line over the length limit, or a
  client silent for ``idle_timeout`` seconds (a half-open connection), is closed.
  A client that disconnects in the middle of a line loses only that partial line,
  which was never acknowledged, so it resends it.
- Bad input: an ``EV`` whose age exceeds ``max_age`` (default one week, ``--max-age``) gets
  ``ERR bad-field`` naming the event and is not stored; such refusals are counted per client
  (``status``, ``stats["events_refused"]``), answered once the count is committed, and are not
  bad lines (no ``max_errors`` close).  Every refusal and close is logged
  (auth at WARNING, closes for too many errors / oversize lines / idle at INFO, each bad
  line at DEBUG with ``-v``).
- One server per database: the store holds an exclusive lock (``<db>.lock``) while it is
  open, so a second ``serve`` on the same ``--db`` is refused, and ``status`` reports a
  server as running only while that lock is held (a killed server releases it).
- Listens on 127.0.0.1 unless told otherwise.  ``start`` binds the port before it opens the
  database and ``serve`` writes a new ``<db>.token`` only once it listens, so a server that cannot
  start (a busy port, a database in use) says why and leaves nothing behind.
"""

from __future__ import annotations

import asyncio
import errno
import json
import logging
import os
import sys
import threading
import time

from . import store_cli
from .cmdline import (
    ArgumentParser,
    add_token_args,
    load_token,
    resolve_token,
    run_main,
    stop_on_signals,
    write_new_token,
)
from .protocol import (
    DEFAULT_MAX_AGE,
    MAX_LINE,
)
from .session import _Connections
from .store import EventStore
from .writer import _Writer

__all__ = ["EventServer", "ServerThread", "load_token", "main"]

log = logging.getLogger("sensorcal_jax.acquisition.server")

DEFAULT_PORT = 5050


class EventServer(_Connections):
    """The asyncio TCP server.  ``await start()``, then ``await serve_forever()``.

    ``port=0`` binds a free port (read it back from ``.port``).
    """

    def __init__(
        self,
        db_path: str | os.PathLike,
        token: str,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        snapshot_dir: str | os.PathLike | None = None,
        hello_timeout: float = 10.0,
        idle_timeout: float = 300.0,
        max_errors: int = 20,
        max_age: float | None = DEFAULT_MAX_AGE,
    ):
        if not isinstance(token, str) or not token or any(c.isspace() for c in token):
            raise ValueError("token must be a non-empty string without whitespace")
        if not (0 <= int(port) < 65536):
            raise ValueError(f"port {port!r} is out of range")
        for name, v in (("hello_timeout", hello_timeout), ("idle_timeout", idle_timeout)) + (
            (("max_age", max_age),) if max_age is not None else ()
        ):
            if not v > 0:
                raise ValueError(f"{name} must be > 0, got {v!r}")
        self.max_age = None if max_age is None else float(max_age)
        self.db_path = os.fspath(db_path)
        self.token = token
        self.host = host
        self.port = int(port)
        self.snapshot_dir = None if snapshot_dir is None else os.fspath(snapshot_dir)
        if self.snapshot_dir is not None:
            os.makedirs(self.snapshot_dir, exist_ok=True)
        self.hello_timeout = float(hello_timeout)
        self.idle_timeout = float(idle_timeout)
        self.max_errors = int(max_errors)
        self.stats = dict(
            connections=0,
            rejected=0,
            events_refused=0,
            bad_lines=0,
            closed_oversize=0,
            closed_idle=0,
            closed_errors=0,
            events_received=0,
        )
        self._store: EventStore | None = None
        self._writer: _Writer | None = None
        self._server: asyncio.base_events.Server | None = None
        self._conns: set[asyncio.StreamWriter] = set()
        self._live: dict[str, int] = {}

    # --- lifecycle ------------------------------------------------------------------
    async def start(self) -> None:
        """Bind the port, open the database, then accept connections.  A port that cannot be bound
        (in use, not permitted) is an OSError naming it, raised before the database is touched; a
        database that cannot be opened closes the port again.  Either way nothing is left behind."""
        loop = asyncio.get_running_loop()
        try:
            self._server = await asyncio.start_server(
                self._handle, self.host, self.port, limit=MAX_LINE + 2, start_serving=False
            )
        except OSError as e:
            err = OSError(_bind_error(self.host, self.port, e))
            err.errno = e.errno
            raise err from None
        try:
            self._store = EventStore(self.db_path)
        except BaseException:
            self._server.close()
            raise
        self._writer = _Writer(self._store, loop)
        self.port = self._server.sockets[0].getsockname()[1]
        self._store.server_started(
            dict(
                pid=os.getpid(),
                address=f"{self.host}:{self.port}",
                started=repr(time.time()),
                running="1",
                heartbeat=repr(time.time()),
            )
        )
        self._writer.start()
        await self._server.start_serving()
        log.info("listening on %s:%d, database %s", self.host, self.port, self.db_path)

    async def serve_forever(self) -> None:
        assert self._server is not None, "call start() first"
        async with self._server:
            await self._server.serve_forever()

    async def stop(self) -> None:
        if self._server is not None:
            self._server.close()
        for w in list(self._conns):
            w.close()
        if self._server is not None:
            try:
                await asyncio.wait_for(self._server.wait_closed(), 5.0)
            except (TimeoutError, Exception):
                pass
        if self._writer is not None:
            self._writer.stop()
            await asyncio.get_running_loop().run_in_executor(None, self._writer.join, 30.0)
        if self._store is not None:
            self._store.close()

    @property
    def storage_stats(self) -> dict:
        w = self._writer
        return {} if w is None else dict(commits=w.n_commits, stored=w.n_stored, duplicates=w.n_duplicates)


def _bind_error(host: str, port: int, e: OSError) -> str:
    """Why the server cannot listen on ``host:port``, in words, with what to do."""
    why = {
        errno.EADDRINUSE: "address already in use (another program, perhaps another server, listens there: "
        "stop it, or give another --port; --port 0 takes any free one)",
        errno.EACCES: "permission denied (ports below 1024 need privileges: give a --port above 1023)",
        errno.EADDRNOTAVAIL: f"{host!r} is not an address of this machine (see --host)",
    }.get(e.errno, e.strerror or str(e))
    return f"cannot listen on {host}:{port}: {why}"


class ServerThread:
    """Run an :class:`EventServer` in a background thread (tests, notebooks, benchmarks)."""

    def __init__(self, *args, **kwargs):
        self.server = EventServer(*args, **kwargs)
        self._loop = asyncio.new_event_loop()
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="event-server", daemon=True)

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)

        async def main():
            self._stop_evt = asyncio.Event()
            await self.server.start()
            self._started.set()
            serve = asyncio.create_task(self.server.serve_forever())
            await self._stop_evt.wait()
            serve.cancel()
            await self.server.stop()

        try:
            self._loop.run_until_complete(main())
        except BaseException as e:
            self._error = e
        finally:
            self._started.set()
            self._loop.close()

    def start(self) -> ServerThread:
        self._thread.start()
        self._started.wait(30)
        if self._error is not None:
            raise self._error
        return self

    @property
    def port(self) -> int:
        return self.server.port

    def stop(self) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stop_evt.set)
            self._thread.join(30)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


# --- the command line ---------------------------------------------------------------------
def _cmd_serve(a) -> int:
    token, new_token_file = resolve_token(a.token, a.token_file, beside=a.db)
    if a.host not in ("127.0.0.1", "localhost", "::1"):
        log.warning("listening on %s: reachable from other machines", a.host)
    srv = EventServer(
        a.db,
        token,
        host=a.host,
        port=a.port,
        snapshot_dir=a.snapshot_dir,
        hello_timeout=a.hello_timeout,
        idle_timeout=a.idle_timeout,
        max_age=None if a.max_age == 0 else a.max_age,
    )

    async def main_async():
        await srv.start()  # (nothing is created when it fails)
        try:
            if new_token_file is not None:
                write_new_token(new_token_file, token)
        except BaseException:
            await srv.stop()
            raise
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        with stop_on_signals(lambda: loop.call_soon_threadsafe(stop.set)):
            # ready only once a SIGTERM would shut it down cleanly
            print(f"listening on {srv.host}:{srv.port} database {srv.db_path}", flush=True)
            task = asyncio.create_task(srv.serve_forever())
            await stop.wait()
            task.cancel()
            await srv.stop()
        print(json.dumps(dict(server=srv.stats, storage=srv.storage_stats)), flush=True)

    asyncio.run(main_async())
    return 0


def main(argv=None) -> int:
    ap = ArgumentParser(
        prog="python -m sensorcal_jax.acquisition.server", description="Durable TCP event server for sensor detections."
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("serve", help="run the server")
    p.add_argument("--db", required=True, help="SQLite event database (created if missing)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"TCP port (default {DEFAULT_PORT}; 0 = any free)")
    add_token_args(p, "file holding the shared secret; default: $SENSORCAL_TOKEN, else <db>.token, created if missing")
    p.add_argument("--snapshot-dir", help="store low-resolution snapshots sent by cameras here")
    p.add_argument("--hello-timeout", type=float, default=10.0)
    p.add_argument("--idle-timeout", type=float, default=300.0, help="close clients silent this long (half-open)")
    p.add_argument(
        "--max-age",
        type=float,
        default=DEFAULT_MAX_AGE,
        help=f"refuse events older than this many seconds (default {DEFAULT_MAX_AGE:g}: one week; 0 = no bound)",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log every bad line too (DEBUG)")
    p.set_defaults(fn=_cmd_serve)
    p = sub.add_parser("status", help="clients, events per sensor, last seen")
    p.add_argument("--db", required=True)
    p.add_argument("--json", action="store_true")
    p.set_defaults(fn=store_cli.cmd_status)
    p = sub.add_parser("export", help="write events.csv (time,sensor) for the topology experiments")
    p.add_argument("--db", required=True)
    p.add_argument("--out", default="events.csv")
    p.add_argument("--since", type=float, help="only events with time >= this (epoch seconds)")
    p.add_argument("--until", type=float, help="only events with time < this")
    p.set_defaults(fn=store_cli.cmd_export)
    p = sub.add_parser("tail", help="print the newest events (time,sensor,seq,client); --follow for live")
    p.add_argument("--db", required=True)
    p.add_argument("-n", "--lines", type=int, default=10)
    p.add_argument("-f", "--follow", action="store_true")
    p.add_argument("--interval", type=float, default=0.5)
    p.add_argument("--duration", type=float, help="with --follow: stop after this many seconds")
    p.set_defaults(fn=store_cli.cmd_tail)
    a = ap.parse_args(argv)
    level = logging.DEBUG if getattr(a, "verbose", False) else logging.INFO if a.cmd == "serve" else logging.WARNING
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(message)s")
    return run_main(a.fn, a)


if __name__ == "__main__":
    sys.exit(main())
