"""One client connection of the event server (see :mod:`sensorcal_jax.acquisition.server` for the design):
authentication, then the session's lines (events, snapshots, PING/BYE barriers, bad lines), with the
back-pressure and acknowledgements of the events awaiting their commit.  ``EventServer`` inherits
``_Connections``; the attributes used here (``stats``, ``_writer``, the timeouts and limits) are its."""

from __future__ import annotations

import asyncio
import hmac
import logging
import os
import socket
import time

from .protocol import MAX_LINE, PROTOCOL_VERSION, Event, Hello, Image, ProtocolError, Simple, parse_client_line

log = logging.getLogger("sensorcal_jax.acquisition.server")  # the server's log: one logger for its messages

_MAX_INFLIGHT = 4096  # per connection: events read but not yet committed


class _Connections:
    """The connection handling of ``EventServer`` (a mixin: ``asyncio.start_server`` calls ``_handle``)."""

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
        acks = _Acks(writer)
        errors = 0
        while True:
            raw = await self._readline(reader, self.idle_timeout)
            if raw is None:
                return
            t_recv = time.time()
            try:
                msg = parse_client_line(raw, self.max_age)
            except ProtocolError as e:
                if e.event is not None:  # a well-formed event refused for good: counted, not a bad line
                    await self._refused(client_id, e, acks)
                    continue
                errors += 1
                if not await self._bad_line(writer, client_id, raw, e, errors):
                    return
                continue
            if isinstance(msg, Event):
                if not await self._event(writer, client_id, msg, t_recv, acks):
                    return
            elif isinstance(msg, Image):
                await self._snapshot(reader, writer, msg, t_recv)
            elif isinstance(msg, Simple):
                # PING and BYE are barriers: every event before them is acknowledged first
                await acks.drained.wait()
                if msg.verb == "PING":
                    writer.write(b"PONG %.6f\n" % time.time())
                else:
                    await writer.drain()
                    return
            else:  # a second HELLO
                errors += 1
                writer.write(b"ERR bad-syntax already authenticated\n")

    async def _bad_line(self, writer, client_id, raw, e: ProtocolError, errors: int) -> bool:
        """Answer a malformed line (``errors`` so far on this connection); False when the connection is closed."""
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
            return False
        writer.write(b"ERR %s %s\n" % (e.code.encode(), e.message.encode("ascii", "replace")))
        await writer.drain()
        return True

    async def _refused(self, client_id: str, e: ProtocolError, acks: _Acks) -> None:
        """Count an event the server will not store, in ``stats["events_refused"]`` and in the client's row
        of the database (``status``); its ``ERR ... (event S Q not stored)`` follows the count's commit."""
        self.stats["events_refused"] += 1
        reason = f"{e.code} {e.message}"
        level = logging.INFO if self.stats["events_refused"] == 1 else logging.DEBUG  # the others with -v
        log.log(level, "client %s: %s", client_id, reason)
        acks.add()
        line = b"ERR %s\n" % reason.encode("ascii", "replace")
        self._writer.submit_refused(client_id, reason, lambda _ok: acks.answer(line))
        if not acks.room.is_set():
            await acks.room.wait()

    async def _event(self, writer, client_id, msg: Event, t_recv: float, acks: _Acks) -> bool:
        """Hand an event to the writer (its ACK follows the commit); False when storage has failed."""
        self.stats["events_received"] += 1
        if self._writer.failed is not None:
            await self._send_close(writer, b"ERR storage the server cannot store events now\n")
            return False
        acks.add()
        row = (msg.sensor, msg.seq, t_recv - msg.age, t_recv, client_id)
        self._writer.submit_event(row, lambda ok, s=msg.sensor, q=msg.seq: acks.acked(s, q, ok))
        if not acks.room.is_set():
            await acks.room.wait()
        # let ACK writes flush without waiting for every single one
        if writer.transport.get_write_buffer_size() > 1 << 16:
            await writer.drain()
        return True

    async def _snapshot(self, reader, writer, msg: Image, t_recv: float) -> None:
        """Read an IMG's bytes and store them (file, then its row) through the writer; ACKIMG or ERR."""
        data = await asyncio.wait_for(reader.readexactly(msg.nbytes), self.idle_timeout)
        if self.snapshot_dir is None:
            writer.write(b"ERR no-snapshots this server does not store snapshots\n")
            return
        path = os.path.join(self.snapshot_dir, f"{msg.sensor}_{msg.seq}.jpg")
        fut = asyncio.get_running_loop().create_future()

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


class _Acks:
    """One connection's events read but not yet committed (or refusals not yet counted): back-pressure
    (``room``: set while fewer than ``_MAX_INFLIGHT`` await their commit), the PING/BYE barrier (``drained``:
    set while none does) and the ACK (or ERR) lines, written as the commits come back (a storage failure
    instead closes the connection)."""

    def __init__(self, writer: asyncio.StreamWriter):
        self.writer = writer
        self.inflight = 0
        self.room = asyncio.Event()
        self.room.set()
        self.drained = asyncio.Event()
        self.drained.set()
        self.storage_failed = False

    def add(self) -> None:
        self.inflight += 1
        self.drained.clear()
        if self.inflight >= _MAX_INFLIGHT:
            self.room.clear()

    def _done(self) -> None:
        self.inflight -= 1
        if self.inflight < _MAX_INFLIGHT:
            self.room.set()
        if self.inflight == 0:
            self.drained.set()

    def answer(self, line: bytes) -> None:
        """A line that waited for a commit (a refusal's ERR, once the refusal is counted)."""
        self._done()
        if not self.writer.is_closing():
            self.writer.write(line)

    def acked(self, sensor: str, seq: int, ok: bool | None) -> None:
        self._done()
        writer = self.writer
        if ok is None:
            if not self.storage_failed:
                self.storage_failed = True
                try:
                    writer.write(b"ERR storage the server cannot store events now\n")
                except Exception:
                    pass
                writer.close()
            return
        if not writer.is_closing():
            writer.write(b"ACK %s %d\n" % (sensor.encode(), seq))
