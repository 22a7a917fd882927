"""The sensor side of the event server: a durable outbox with reconnect and resend.

``EventClient.submit(sensor, t_detect)`` writes the event into the outbox (an
SQLite file, WAL mode: :mod:`.outbox`) and returns at once; a background thread keeps a TCP
connection to the server, sends every event that is not yet acknowledged and
removes it from the outbox when the server's ``ACK`` arrives.  If the server is
down or the network drops, events wait in the outbox (on disk, so a restart of
the client loses nothing either) and are resent on the next connection; the
server stores ``(sensor, seq)`` once, so resends never duplicate.  Offline
operation is the same thing with the server away for longer: the outbox is the
local file, replayed on reconnection.  A connection that cannot be made is logged
(``connection refused``, once per outage) as soon as it fails.

Sequence numbers are per sensor and kept in the outbox, so they stay unique
across client restarts.  Without an outbox file (``outbox=None``) pending events
live in memory only (lost if the client process dies) and sequence numbers
start at the current time in microseconds, which keeps them unique across
restarts too.

What happened to each event is counted: ``stats["acked"]`` (stored by the server),
``stats["refused"]`` (refused for good, ``ERR ... (event <sensor> <seq> not stored)``, e.g.
an age above the server's ``--max-age``; dropped from the outbox, since a resend would be
refused again, with the server's reasons in :attr:`EventClient.refusals`) and
:attr:`EventClient.pending` (not acknowledged yet).

Fatal errors stop the connection thread and are kept in :attr:`EventClient.error`
(``flush`` returns at once): a wrong token (the server's ``ERR auth``; retrying cannot
make it right) and, with ``wait_for_server=False``, a first connection that fails (a dead
server).  Events stay in the outbox either way.  ``on_fatal(error)`` is called from the
thread (the command lines stop on it); without it the error is logged.

The outbox commits with ``synchronous=NORMAL``: it survives the client process
being killed, but not necessarily a power cut of the sensor's computer.
"""

from __future__ import annotations

import collections
import logging
import socket
import sys
import threading
import time
from collections.abc import Callable

from .cmdline import (
    ArgumentParser,
    add_token_args,
    load_token,
    run_main,
    server_address,
    setup_logging,
    stop_on_signals,
)
from .delivery import count_refusal, delivery_report, in_words
from .events_format import read_events_file
from .outbox import Outbox
from .protocol import MAX_IMAGE_BYTES, format_event, format_hello, refusal_reason, refused_event
from .sink import validate_event, validate_sensor_label

__all__ = ["EventClient", "Outbox", "AuthError", "main"]

log = logging.getLogger("sensorcal_jax.acquisition.client")


class AuthError(RuntimeError):
    pass


class EventClient:
    """Send detection events to an event server, durably.

    Parameters: ``host``, ``port`` of the server; ``client_id`` (a label) and the
    shared ``token``; ``outbox`` file path (recommended) or None; ``window``: the most
    events in flight without an ACK; reconnect backoff from ``backoff_initial`` doubling
    to ``backoff_max`` seconds; ``wait_for_server``: False makes a failed first connection
    fatal (see the module doc, as ``on_fatal``).  ``submit`` never blocks on the network.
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
        wait_for_server: bool = True,
        on_fatal: Callable[[BaseException], None] | None = None,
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
        self.wait_for_server = bool(wait_for_server)
        self.on_fatal = on_fatal
        self.error: BaseException | None = None
        self.refusals: dict[str, dict] = {}  # reason (values masked) -> n, example, t_min, t_max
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
            resumed=0,
            sent=0,
            resent=0,
            acked=0,
            refused=0,
            reconnects=0,
            errors=0,
            connected=False,
            last_error=None,
            auth_failed=False,
        )
        for sensor, seq, t in self.outbox.load_pending():
            self._pending[(sensor, seq)] = t
        self.stats["resumed"] = len(self._pending)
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

    def _waiting(self) -> str:
        path = self.outbox.path
        return f"events wait in the outbox {path}" if path else "events wait in memory only (no outbox file)"

    def unsent(self) -> str:
        """Where the events not yet acknowledged are: ``N events not acknowledged, kept in the outbox PATH``."""
        where = f"kept in the outbox {self.outbox.path}" if self.outbox.path else "not kept (no outbox file)"
        return f"{self.pending} events not acknowledged, {where}"

    def flush(self, timeout: float | None = None) -> bool:
        """Wait until every submitted event is acknowledged or refused (and queued snapshots are
        handed to the socket); False on timeout, and at once after a fatal error."""
        end = None if timeout is None else time.monotonic() + timeout
        with self._cv:
            while (self._pending or self._images) and self.error is None:
                left = None if end is None else end - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._cv.wait(left if left is not None else 1.0)
            return not (self._pending or self._images)

    def close(self, timeout: float = 10.0, warn: bool = True) -> bool:
        """Flush (up to ``timeout``), then stop.  Unacknowledged events stay in the outbox (a
        warning says how many and where, unless ``warn`` is False)."""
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
        if self.pending and warn:
            log.warning("client %s closed: %s", self.client_id, self.unsent())
        self.outbox.close()
        return ok

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _fail(self, error: BaseException) -> None:
        """A fatal error: kept, waiters woken, the owner told (``on_fatal``) or the error logged."""
        with self._cv:
            self.error = error
            self.stats["last_error"] = str(error)
            self._cv.notify_all()
        if self.on_fatal is not None:
            self.on_fatal(error)
        else:
            log.error("%s; %s", error, self._waiting())

    def _refused(self, line: bytes, key: tuple[str, int], t: float) -> None:
        """Count an event the server refused for good, by the server's reason (called under the lock)."""
        self.stats["refused"] += 1
        reason = refusal_reason(line)
        if count_refusal(self.refusals, reason, t):  # the first for this reason
            log.warning("server refused event %s %d: %s (more for this reason are counted, not logged)", *key, reason)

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
                            key = refused_event(line)
                            if key is None:
                                log.warning("server said %s", self.stats["last_error"])
                            elif key in self._pending:  # refused for good: a resend would be
                                t = self._pending.pop(key)  # refused again (e.g. too old)
                                self._inflight.pop(key, None)
                                self._refused(line, key, t)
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
        failures = 0  # connection attempts failed in a row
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
            except AuthError as e:  # the token does not become right by retrying
                self.stats["auth_failed"] = True
                self._fail(e)
                return
            except OSError as e:
                why = f"cannot connect to the event server {self.host}:{self.port}: {in_words(e)}"
                self.stats["last_error"] = why
                if self._conn_id == 0 and not self.wait_for_server:
                    self._fail(ConnectionError(f"{why} (is it running?)"))
                    return
                if failures == 0:
                    log.warning("%s; %s, retrying", why, self._waiting())
                failures += 1
                self._sleep(backoff)
                backoff = min(backoff * 2, self.backoff_max)
                continue
            if failures:
                log.info("connected to the event server %s:%d after %d failed attempts", self.host, self.port, failures)
            first = False
            failures = 0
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
    if args.events is None and args.outbox is None:
        raise ValueError("give an events file, or --outbox PATH alone to send what that outbox holds")
    times, sensors = read_events_file(args.events) if args.events is not None else ([], [])
    for s in set(sensors):
        validate_sensor_label(s)
    token = load_token(args.token, args.token_file)
    host, port = args.server
    stop = threading.Event()
    # a fatal error (one line, below) does not stop the rows going into the outbox: the next run sends them
    client = EventClient(
        host,
        port,
        args.client_id,
        token,
        outbox=args.outbox,
        wait_for_server=args.wait_for_server,
        on_fatal=lambda e: None,
    )
    n = 0
    with stop_on_signals(stop.set):
        for t, s in zip(times, sensors):
            if stop.is_set():
                break
            client.submit(s, t)
            n += 1
        end = time.monotonic() + args.timeout
        while not stop.is_set() and client.error is None and client.pending and time.monotonic() < end:
            client.flush(0.2)
        client.close(timeout=0.5, warn=False)
    if client.error is not None:  # one line: the wrong token, the dead server
        print(f"error: {client.error}; {client.unsent()}", file=sys.stderr, flush=True)
        return 2
    source = args.events if args.events is not None else f"outbox {args.outbox}"
    lines = delivery_report(client, source, n_rows=len(times), n_submitted=n, timeout=args.timeout)
    print("\n".join(lines), file=sys.stderr, flush=True)
    return 0 if n == len(times) and client.pending == 0 and client.stats["refused"] == 0 else 1


def main(argv=None) -> int:
    """``python -m sensorcal_jax.acquisition.client EVENTS.csv --server HOST:PORT``: send the
    rows of an events file (e.g. one a sensor wrote offline) to the server, each at its time."""
    p = ArgumentParser(
        prog="python -m sensorcal_jax.acquisition.client",
        description="Send the events of an events file (time,sensor) to the event server and wait until "
        "they are acknowledged; print how many were stored, refused (with the server's reason) and left "
        "pending. Every run sends every row again. Exit status: 0 all stored, 1 some refused or pending, "
        "2 an error (usage, a wrong token, no server).",
    )
    p.add_argument(
        "events",
        nargs="?",
        help="events CSV (header time,sensor; e.g. written by --events-csv); none: send only what --outbox holds",
    )
    p.add_argument("--server", type=server_address, required=True, metavar="HOST:PORT", help="event server")
    add_token_args(p, "file holding the server token")
    p.add_argument("--client-id", default="replay", help="client id at the server (default replay)")
    p.add_argument("--outbox", metavar="PATH", help="durable outbox: what is not acknowledged stays there")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for the acknowledgements")
    p.add_argument(
        "--wait-for-server",
        action="store_true",
        help="a server that cannot be reached is retried until --timeout (default: an error at once)",
    )
    args = p.parse_args(argv)
    setup_logging(logging.WARNING)
    return run_main(_send_file, args)


if __name__ == "__main__":
    sys.exit(main())
