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
  ``ERR bad-field`` naming the event and is not stored.  Every refusal and close is logged
  (auth at WARNING, closes for too many errors / oversize lines / idle at INFO, each bad
  line at DEBUG with ``-v``).
- One server per database: the store holds an exclusive lock (``<db>.lock``) while it is
  open, so a second ``serve`` on the same ``--db`` is refused, and ``status`` reports a
  server as running only while that lock is held (a killed server releases it).
- Listens on 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import os
import queue
import socket
import sys
import threading
import time
from collections.abc import Callable

from . import store_cli
from .cmdline import ArgumentParser, add_token_args, load_token, run_main, stop_on_signals
from .protocol import (
    DEFAULT_MAX_AGE,
    MAX_LINE,
    PROTOCOL_VERSION,
    Event,
    Hello,
    Image,
    ProtocolError,
    Simple,
    parse_client_line,
)
from .store import EventStore

__all__ = ["EventServer", "ServerThread", "load_token", "main"]

log = logging.getLogger("sensorcal_jax.acquisition.server")

DEFAULT_PORT = 5050
_MAX_INFLIGHT = 4096  # per connection: events read but not yet committed


class _Writer(threading.Thread):
    """The only thread that writes the database: group commits, then callbacks."""

    def __init__(self, store: EventStore, loop: asyncio.AbstractEventLoop, batch_max: int = 5000):
        super().__init__(name="event-writer", daemon=True)
        self.store = store
        self.loop = loop
        self.q: queue.Queue = queue.Queue()
        self.batch_max = batch_max
        self.failed: BaseException | None = None
        self.n_commits = 0
        self.n_stored = 0
        self.n_duplicates = 0
        self._stopping = threading.Event()

    def submit_event(self, row, callback: Callable[[bool | None], None]) -> None:
        self.q.put(("ev", row, callback))

    def submit_call(self, fn: Callable[[EventStore], object], callback=None) -> None:
        self.q.put(("call", fn, callback))

    def stop(self) -> None:
        self._stopping.set()
        self.q.put(("stop", None, None))

    def _done(self, cb, value) -> None:
        if cb is None:
            return
        try:
            self.loop.call_soon_threadsafe(cb, value)
        except RuntimeError:  # loop closed during shutdown
            pass

    def run(self) -> None:
        last_hb = 0.0
        stopping = False
        while True:
            try:
                item = self.q.get(timeout=1.0)
            except queue.Empty:
                item = None
            batch = [] if item is None else [item]
            while len(batch) < self.batch_max:
                try:
                    batch.append(self.q.get_nowait())
                except queue.Empty:
                    break
            evs = [b for b in batch if b[0] == "ev"]
            if evs:
                if self.failed is not None:
                    for _, _, cb in evs:
                        self._done(cb, None)
                else:
                    try:
                        new = self.store.insert_events([row for _, row, _ in evs])
                    except Exception as e:  # disk full, I/O error: never ack
                        log.error("storage failure, events are not acknowledged: %s", e)
                        self.failed = e
                        for _, _, cb in evs:
                            self._done(cb, None)
                    else:
                        self.n_commits += 1
                        for (_, _, cb), ok in zip(evs, new):
                            if ok:
                                self.n_stored += 1
                            else:
                                self.n_duplicates += 1
                            self._done(cb, ok)
            for kind, fn, cb in batch:
                if kind == "call":
                    try:
                        res = fn(self.store)
                    except Exception as e:
                        log.error("storage call failed: %s", e)
                        res = e
                    self._done(cb, res)
                elif kind == "stop":
                    stopping = True
            now = time.time()
            if self.failed is None and (now - last_hb >= 1.0 or stopping):
                try:
                    self.store.heartbeat(now, running=not stopping)
                except Exception as e:
                    log.error("heartbeat failed: %s", e)
                last_hb = now
            if stopping and self.q.empty():
                return


class EventServer:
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
            connections=0, rejected=0, bad_lines=0, closed_oversize=0, closed_idle=0, closed_errors=0, events_received=0
        )
        self._store: EventStore | None = None
        self._writer: _Writer | None = None
        self._server: asyncio.base_events.Server | None = None
        self._conns: set[asyncio.StreamWriter] = set()
        self._live: dict[str, int] = {}

    # --- lifecycle ------------------------------------------------------------------
    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._store = EventStore(self.db_path)
        self._writer = _Writer(self._store, loop)
        self._server = await asyncio.start_server(self._handle, self.host, self.port, limit=MAX_LINE + 2)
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

    # --- one connection ---------------------------------------------------------------
    async def _readline(self, reader: asyncio.StreamReader, timeout: float) -> bytes | None:
        """One line without its newline; None at a clean EOF.  Raises on oversize/timeout."""
        try:
            raw = await asyncio.wait_for(reader.readuntil(b"\n"), timeout)
        except asyncio.IncompleteReadError:
            return None  # EOF (a partial line, if any, is dropped: it was never acknowledged)
        return raw[:-1]

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        host, port = writer.get_extra_info("peername")[:2]
        peer = f"{host}:{port}"
        sock = writer.get_extra_info("socket")
        if sock is not None:
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except OSError:
                pass
        self._conns.add(writer)
        self.stats["connections"] += 1
        client_id = None
        try:
            client_id = await self._authenticate(reader, writer, peer)
            if client_id is None:
                return
            await self._session(reader, writer, client_id)
        except TimeoutError:  # (a subclass of OSError: must come first)
            self.stats["closed_idle"] += 1
            limit = self.hello_timeout if client_id is None else self.idle_timeout
            log.info("closed idle connection from %s (client %s): silent for %g s", peer, client_id, limit)
            await self._send_close(writer, b"ERR timeout connection idle\n")
        except (ConnectionError, OSError, asyncio.IncompleteReadError):
            pass  # the client went away (mid-snapshot too): nothing unacknowledged is lost
        except (asyncio.LimitOverrunError, ValueError):  # ValueError: the limit exceeded mid-line
            self.stats["closed_oversize"] += 1
            log.info("closed connection from %s (client %s): a line over %d bytes", peer, client_id, MAX_LINE)
            await self._send_close(writer, b"ERR line-too-long lines are limited to %d bytes\n" % MAX_LINE)
        finally:
            self._conns.discard(writer)
            if client_id is not None and self._writer is not None:
                now = time.time()
                self._writer.submit_call(lambda s: s.client_disconnected(client_id, now))
            try:
                writer.close()
            except Exception:
                pass

    async def _send_close(self, writer: asyncio.StreamWriter, msg: bytes) -> None:
        try:
            writer.write(msg)
            await asyncio.wait_for(writer.drain(), 2.0)
        except Exception:
            pass

    async def _authenticate(self, reader, writer, peer) -> str | None:
        raw = await self._readline(reader, self.hello_timeout)
        if raw is None:
            return None
        try:
            msg = parse_client_line(raw, self.max_age)
        except ProtocolError as e:
            msg = e
        if not isinstance(msg, Hello) or not hmac.compare_digest(msg.token.encode(), self.token.encode()):
            self.stats["rejected"] += 1
            cid = msg.client_id if isinstance(msg, Hello) else None
            if isinstance(msg, Hello):
                why = "wrong token"
            elif isinstance(msg, ProtocolError) and raw.startswith(b"HELLO "):
                why = f"bad HELLO: {msg.message}"  # the id or the token's form: say which
            else:
                why = "the first line must be HELLO <client_id> <token>"
            log.warning("rejected connection from %s (client %s): %s", peer, cid, why)
            if cid is not None and self._writer is not None:
                now = time.time()
                self._writer.submit_call(lambda s: s.client_rejected(cid, peer, now))
            await self._send_close(writer, b"ERR auth %s\n" % why.encode("ascii", "replace"))
            return None
        now = time.time()
        self._writer.submit_call(lambda s: s.client_connected(msg.client_id, peer, now))
        writer.write(b"OK %.6f %d\n" % (now, PROTOCOL_VERSION))
        await writer.drain()
        log.info("client %s connected from %s", msg.client_id, peer)
        return msg.client_id

    async def _session(self, reader, writer, client_id: str) -> None:
        loop = asyncio.get_running_loop()
        inflight = 0
        room = asyncio.Event()  # set while fewer than _MAX_INFLIGHT events await their commit
        room.set()
        drained = asyncio.Event()  # set while no event awaits its commit
        drained.set()
        errors = 0
        storage_failed = False

        def acked(sensor: str, seq: int, ok: bool | None) -> None:
            nonlocal inflight, storage_failed
            inflight -= 1
            if inflight < _MAX_INFLIGHT:
                room.set()
            if inflight == 0:
                drained.set()
            if ok is None:
                if not storage_failed:
                    storage_failed = True
                    try:
                        writer.write(b"ERR storage the server cannot store events now\n")
                    except Exception:
                        pass
                    writer.close()
                return
            if not writer.is_closing():
                writer.write(b"ACK %s %d\n" % (sensor.encode(), seq))

        while True:
            raw = await self._readline(reader, self.idle_timeout)
            if raw is None:
                return
            t_recv = time.time()
            try:
                msg = parse_client_line(raw, self.max_age)
            except ProtocolError as e:
                errors += 1
                self.stats["bad_lines"] += 1
                log.debug("client %s: bad line %r: %s", client_id, raw[:80], e)
                if errors > self.max_errors:
                    self.stats["closed_errors"] += 1
                    log.info("closed connection of client %s: more than %d bad lines", client_id, self.max_errors)
                    await self._send_close(
                        writer,
                        b"ERR too-many-errors more than %d bad lines on this "
                        b"connection (the limit), closing\n" % self.max_errors,
                    )
                    return
                writer.write(b"ERR %s %s\n" % (e.code.encode(), e.message.encode("ascii", "replace")))
                await writer.drain()
                continue
            if isinstance(msg, Event):
                self.stats["events_received"] += 1
                if self._writer.failed is not None:
                    await self._send_close(writer, b"ERR storage the server cannot store events now\n")
                    return
                inflight += 1
                drained.clear()
                if inflight >= _MAX_INFLIGHT:
                    room.clear()
                row = (msg.sensor, msg.seq, t_recv - msg.age, t_recv, client_id)
                self._writer.submit_event(row, lambda ok, s=msg.sensor, q=msg.seq: acked(s, q, ok))
                if not room.is_set():
                    await room.wait()
                # let ACK writes flush without waiting for every single one
                if writer.transport.get_write_buffer_size() > 1 << 16:
                    await writer.drain()
            elif isinstance(msg, Image):
                data = await asyncio.wait_for(reader.readexactly(msg.nbytes), self.idle_timeout)
                if self.snapshot_dir is None:
                    writer.write(b"ERR no-snapshots this server does not store snapshots\n")
                    continue
                path = os.path.join(self.snapshot_dir, f"{msg.sensor}_{msg.seq}.jpg")
                fut = loop.create_future()

                def save(store, path=path, data=data, m=msg, t=t_recv):
                    tmp = path + ".tmp"
                    with open(tmp, "wb") as f:
                        f.write(data)
                        f.flush()
                        os.fsync(f.fileno())
                    os.replace(tmp, path)
                    store.insert_snapshot(m.sensor, m.seq, path, t)
                    return True

                self._writer.submit_call(save, lambda r, fut=fut: fut.done() or fut.set_result(r))
                r = await fut
                if r is True:
                    writer.write(b"ACKIMG %s %d\n" % (msg.sensor.encode(), msg.seq))
                else:
                    writer.write(b"ERR storage could not store the snapshot\n")
            elif isinstance(msg, Simple):
                # PING and BYE are barriers: every event before them is acknowledged first
                await drained.wait()
                if msg.verb == "PING":
                    writer.write(b"PONG %.6f\n" % time.time())
                else:
                    await writer.drain()
                    return
            else:  # a second HELLO
                errors += 1
                writer.write(b"ERR bad-syntax already authenticated\n")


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
    token = load_token(a.token, a.token_file, create_beside=a.db)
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
        await srv.start()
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
