"""The sensor side of the event server: a durable outbox with reconnect and resend.

``EventClient.submit(sensor, t_detect)`` writes the event into the outbox (an
SQLite file, WAL mode) and returns at once; a background thread keeps a TCP
connection to the server, sends every event that is not yet acknowledged and
removes it from the outbox when the server's ``ACK`` arrives.  If the server is
down or the network drops, events wait in the outbox (on disk, so a restart of
the client loses nothing either) and are resent on the next connection; the
server stores ``(sensor, seq)`` once, so resends never duplicate.  Offline
operation is the same thing with the server away for longer: the outbox is the
local file, replayed on reconnection.

Sequence numbers are per sensor and kept in the outbox, so they stay unique
across client restarts.  Without an outbox file (``outbox=None``) pending events
live in memory only (lost if the client process dies) and sequence numbers
start at the current time in microseconds, which keeps them unique across
restarts too.

An event the server refuses for good (``ERR ... (event <sensor> <seq> not stored)``,
e.g. an age above the server's ``--max-age``) is dropped from the outbox with a
warning and counted in ``stats["refused"]``: resending it would be refused again.

The outbox commits with ``synchronous=NORMAL``: it survives the client process
being killed, but not necessarily a power cut of the sensor's computer.
"""

from __future__ import annotations

import collections
import logging
import os
import socket
import sqlite3
import sys
import threading
import time

from .cmdline import (
    ArgumentParser,
    add_token_args,
    load_token,
    run_main,
    server_address,
    setup_logging,
    stop_on_signals,
)
from .events_format import read_events_file
from .protocol import MAX_IMAGE_BYTES, format_event, format_hello, refused_event
from .sink import validate_event, validate_sensor_label

__all__ = ["EventClient", "Outbox", "AuthError", "main"]

log = logging.getLogger("sensorcal_jax.acquisition.client")


class AuthError(RuntimeError):
    pass


class Outbox:
    """Unacknowledged events and per-sensor sequence counters, on disk or in memory."""

    def __init__(self, path: str | os.PathLike | None = None):
        self.path = None if path is None else os.fspath(path)
        self._lock = threading.Lock()
        self._mem_next: dict[str, int] = {}
        self.db = None
        if self.path is not None:
            try:
                self.db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
                self.db.execute("PRAGMA journal_mode=WAL")
                self.db.execute("PRAGMA synchronous=NORMAL")
                self.db.executescript(
                    "CREATE TABLE IF NOT EXISTS outbox(sensor TEXT NOT NULL, seq INTEGER NOT NULL, "
                    "t_detect REAL NOT NULL, PRIMARY KEY(sensor, seq));"
                    "CREATE TABLE IF NOT EXISTS seqs(sensor TEXT PRIMARY KEY, next INTEGER NOT NULL);"
                )
            except sqlite3.DatabaseError as e:
                raise ValueError(f"outbox {self.path!r} is not a usable outbox file: {e}") from None

    def add(self, sensor: str, t_detect: float) -> int:
        with self._lock:
            if self.db is None:
                seq = self._mem_next.get(sensor)
                if seq is None:
                    seq = time.time_ns() // 1000
                self._mem_next[sensor] = seq + 1
                return seq
            cur = self.db.cursor()
            cur.execute("BEGIN IMMEDIATE")
            try:
                row = cur.execute("SELECT next FROM seqs WHERE sensor=?", (sensor,)).fetchone()
                seq = 0 if row is None else row[0]
                cur.execute("INSERT OR REPLACE INTO seqs(sensor, next) VALUES (?,?)", (sensor, seq + 1))
                cur.execute("INSERT INTO outbox(sensor, seq, t_detect) VALUES (?,?,?)", (sensor, seq, t_detect))
                cur.execute("COMMIT")
            except BaseException:
                cur.execute("ROLLBACK")
                raise
            return seq

    def remove(self, keys) -> None:
        if self.db is None or not keys:
            return
        with self._lock:
            cur = self.db.cursor()
            cur.execute("BEGIN")
            cur.executemany("DELETE FROM outbox WHERE sensor=? AND seq=?", keys)
            cur.execute("COMMIT")

    def load_pending(self) -> list[tuple[str, int, float]]:
        if self.db is None:
            return []
        with self._lock:
            return self.db.execute("SELECT sensor, seq, t_detect FROM outbox ORDER BY t_detect, seq").fetchall()

    def close(self) -> None:
        if self.db is not None:
            with self._lock:
                self.db.close()
                self.db = None


class EventClient:
    """Send detection events to an event server, durably.

    Parameters: ``host``, ``port`` of the server; ``client_id`` (a label) and the
    shared ``token``; ``outbox`` file path (recommended) or None; ``window``: the most
    events in flight without an ACK; reconnect backoff from ``backoff_initial`` doubling
    to ``backoff_max`` seconds.  ``submit`` never blocks on the network.
    """

    def __init__(
        self,
        host: str,
        port: int,
        client_id: str,
        token: str,
        outbox=None,
        window: int = 256,
        connect_timeout: float = 5.0,
        backoff_initial: float = 0.2,
        backoff_max: float = 10.0,
        record_latency: bool = False,
    ):
        validate_sensor_label(client_id)
        format_hello(client_id, token)  # validates the token
        if not (0 < int(port) < 65536):
            raise ValueError(f"port {port!r} is out of range")
        if window < 1:
            raise ValueError("window must be >= 1")
        self.host, self.port, self.client_id, self._token = host, int(port), client_id, token
        self.window = int(window)
        self.connect_timeout = connect_timeout
        self.backoff_initial, self.backoff_max = backoff_initial, backoff_max
        self.outbox = Outbox(outbox)
        self._cv = threading.Condition()
        self._pending: dict[tuple[str, int], float] = {}  # insertion-ordered
        self._queue: collections.deque = collections.deque()
        self._inflight: dict[tuple[str, int], float] = {}
        self._images: collections.deque = collections.deque()
        self._closing = False
        self._sock: socket.socket | None = None
        self._conn_id = 0
        self.record_latency = record_latency
        self.latencies: list[float] = []
        self.acked_keys: set[tuple[str, int]] | None = set() if record_latency else None
        self.stats = dict(
            submitted=0,
            sent=0,
            resent=0,
            acked=0,
            reconnects=0,
            errors=0,
            connected=False,
            last_error=None,
            auth_failed=False,
            refused=0,
        )
        for sensor, seq, t in self.outbox.load_pending():
            self._pending[(sensor, seq)] = t
        if self._pending:
            log.info("outbox %s: %d events from an earlier run will be resent", outbox, len(self._pending))
        self._thread = threading.Thread(target=self._run, name=f"event-client-{client_id}", daemon=True)
        self._thread.start()

    # --- the sink API -------------------------------------------------------------------
    def submit(self, sensor: str, t_detect: float) -> int:
        t = validate_event(sensor, t_detect)
        if self._closing:
            raise RuntimeError("EventClient is closed")
        seq = self.outbox.add(sensor, t)
        with self._cv:
            key = (sensor, seq)
            self._pending[key] = t
            self._queue.append(key)
            self.stats["submitted"] += 1
            self._cv.notify_all()
        return seq

    def submit_snapshot(self, sensor: str, seq: int, jpeg: bytes) -> None:
        """Best effort: a low-resolution image for event (sensor, seq); not kept in the outbox."""
        if len(jpeg) > MAX_IMAGE_BYTES:
            raise ValueError(f"snapshot is {len(jpeg)} bytes, the limit is {MAX_IMAGE_BYTES}")
        with self._cv:
            self._images.append((sensor, seq, bytes(jpeg)))
            self._cv.notify_all()

    @property
    def pending(self) -> int:
        with self._cv:
            return len(self._pending)

    def flush(self, timeout: float | None = None) -> bool:
        """Wait until every submitted event is acknowledged (and queued snapshots are
        handed to the socket); False on timeout."""
        end = None if timeout is None else time.monotonic() + timeout
        with self._cv:
            while self._pending or self._images:
                left = None if end is None else end - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._cv.wait(left if left is not None else 1.0)
            return True

    def close(self, timeout: float = 10.0) -> bool:
        """Flush (up to ``timeout``), then stop.  Unacknowledged events stay in the outbox."""
        ok = self.flush(timeout)
        with self._cv:
            self._closing = True
            self._cv.notify_all()
            s = self._sock
        if s is not None:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._thread.join(timeout + 5)
        n = self.pending
        if n:
            log.warning(
                "client %s closed with %d unacknowledged events (kept in the outbox %s)",
                self.client_id,
                n,
                self.outbox.path,
            )
        self.outbox.close()
        return ok

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- the connection thread ------------------------------------------------------------
    def _connect(self) -> socket.socket:
        s = socket.create_connection((self.host, self.port), timeout=self.connect_timeout)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
        s.sendall(format_hello(self.client_id, self._token))
        f = s.makefile("rb")
        line = f.readline(600)
        if not line.startswith(b"OK "):
            s.close()
            if line.startswith(b"ERR auth"):
                why = line[len(b"ERR auth") :].decode("ascii", "replace").strip() or "wrong token"
                raise AuthError(f"server {self.host}:{self.port} rejected client {self.client_id!r}: {why}")
            raise ConnectionError(f"unexpected greeting {line[:80]!r}")
        s.settimeout(None)
        return s

    def _reader(self, s: socket.socket, conn_id: int) -> None:
        buf = b""
        try:
            while True:
                chunk = s.recv(65536)
                if not chunk:
                    break
                buf += chunk
                if b"\n" not in buf:
                    if len(buf) > 4096:  # a server never sends such lines
                        break
                    continue
                *lines, buf = buf.split(b"\n")
                done = []
                now = time.monotonic()
                with self._cv:
                    for line in lines:
                        if line.startswith(b"ACK "):
                            parts = line.split()
                            if len(parts) != 3 or not (parts[2].isascii() and parts[2].isdigit()):
                                continue
                            key = (parts[1].decode("ascii", "replace"), int(parts[2]))
                            if key in self._pending:
                                del self._pending[key]
                                self.stats["acked"] += 1
                                t0 = self._inflight.pop(key, None)
                                if self.record_latency:
                                    if t0 is not None:
                                        self.latencies.append(now - t0)
                                    self.acked_keys.add(key)
                                done.append(key)
                            self._inflight.pop(key, None)
                        elif line.startswith(b"ERR "):
                            self.stats["errors"] += 1
                            self.stats["last_error"] = line.decode("ascii", "replace").strip()
                            log.warning("server said %s", self.stats["last_error"])
                            key = refused_event(line)
                            if key is not None and key in self._pending:  # refused for good: a resend
                                del self._pending[key]  # would be refused again (e.g. too old)
                                self._inflight.pop(key, None)
                                self.stats["refused"] += 1
                                done.append(key)
                    self._cv.notify_all()
                # outside the lock: the outbox may lag the in-memory state by one
                # batch; at worst an acknowledged event is resent after a crash
                # (the server stores it once)
                self.outbox.remove(done)
        except (OSError, ValueError):
            pass
        finally:
            with self._cv:
                if self._conn_id == conn_id:
                    self._sock = None
                self._cv.notify_all()
            try:
                s.close()
            except OSError:
                pass

    def _run(self) -> None:
        backoff = self.backoff_initial
        first = True
        while True:
            with self._cv:
                if self._closing:
                    return
                while (
                    not self._pending
                    and not self._images
                    and not self._closing
                    and first is False
                    and self._sock is None
                ):
                    # nothing to send: stay disconnected until there is
                    self._cv.wait(1.0)
                if self._closing:
                    return
            try:
                s = self._connect()
            except AuthError as e:
                self.stats["auth_failed"] = True
                self.stats["last_error"] = str(e)
                log.error("%s", e)
                self._sleep(self.backoff_max)
                continue
            except OSError as e:
                self.stats["last_error"] = f"connect: {e}"
                self._sleep(backoff)
                backoff = min(backoff * 2, self.backoff_max)
                continue
            first = False
            backoff = self.backoff_initial
            with self._cv:
                self._conn_id += 1
                conn_id = self._conn_id
                self._sock = s
                resend = [k for k in self._pending if k in self._inflight]
                self.stats["resent"] += len(resend)
                self._inflight.clear()
                self._queue = collections.deque(self._pending.keys())
                self.stats["connected"] = True
                if conn_id > 1:
                    self.stats["reconnects"] += 1
            rt = threading.Thread(target=self._reader, args=(s, conn_id), daemon=True)
            rt.start()
            self._send_loop(s, conn_id)
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            rt.join(5)
            with self._cv:
                self.stats["connected"] = False

    def _sleep(self, dt: float) -> None:
        with self._cv:
            if not self._closing:
                self._cv.wait(dt)

    def _send_loop(self, s: socket.socket, conn_id: int) -> None:
        while True:
            with self._cv:
                while True:
                    if self._closing or self._conn_id != conn_id or self._sock is None:
                        return
                    if self._images:
                        img = self._images.popleft()
                        break
                    img = None
                    if self._queue and len(self._inflight) < self.window:
                        break
                    self._cv.wait(1.0)
                batch = []
                now_wall = time.time()
                now = time.monotonic()
                while self._queue and len(self._inflight) < self.window and len(batch) < 128:
                    key = self._queue.popleft()
                    t = self._pending.get(key)
                    if t is None or key in self._inflight:
                        continue
                    self._inflight[key] = now
                    batch.append(format_event(key[0], key[1], now_wall - t))
                self.stats["sent"] += len(batch)
            try:
                if batch:
                    s.sendall(b"".join(batch))
                if img is not None:
                    sensor, seq, data = img
                    s.sendall(b"IMG %s %d %d\n" % (sensor.encode(), seq, len(data)) + data)
            except OSError as e:
                self.stats["last_error"] = f"send: {e}"
                return


# --- the command line: send an events file ----------------------------------------------
def _send_file(args) -> int:
    times, sensors = read_events_file(args.events)
    for s in set(sensors):
        validate_sensor_label(s)
    token = load_token(args.token, args.token_file)
    host, port = args.server
    stop = threading.Event()
    client = EventClient(host, port, args.client_id, token, outbox=args.outbox)
    n = 0
    with stop_on_signals(stop.set):
        for t, s in zip(times, sensors):
            if stop.is_set():
                break
            client.submit(s, t)
            n += 1
        end = time.monotonic() + args.timeout
        while not stop.is_set() and client.pending and time.monotonic() < end:
            client.flush(0.2)
        left = client.pending
        client.close(timeout=0.5)
    print(
        f"{args.events}: {n} of {len(times)} events submitted, {n - left} acknowledged by {host}:{port}"
        + (f", {left} kept in the outbox {args.outbox}" if left and args.outbox else ""),
        file=sys.stderr,
    )
    return 0 if n == len(times) and left == 0 else 1


def main(argv=None) -> int:
    """``python -m sensorcal_jax.acquisition.client EVENTS.csv --server HOST:PORT``: send the
    rows of an events file (e.g. one a sensor wrote offline) to the server, each at its time."""
    p = ArgumentParser(
        prog="python -m sensorcal_jax.acquisition.client",
        description="Send the events of an events file (time,sensor) to the event server "
        "and wait until they are acknowledged. Every run sends every row again.",
    )
    p.add_argument("events", help="events CSV (header time,sensor; e.g. written by --events-csv)")
    p.add_argument("--server", type=server_address, required=True, metavar="HOST:PORT", help="event server")
    add_token_args(p, "file holding the server token")
    p.add_argument("--client-id", default="replay", help="client id at the server (default replay)")
    p.add_argument("--outbox", metavar="PATH", help="durable outbox: what is not acknowledged stays there")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for the acknowledgements")
    args = p.parse_args(argv)
    setup_logging(logging.WARNING)
    return run_main(_send_file, args)


if __name__ == "__main__":
    sys.exit(main())
