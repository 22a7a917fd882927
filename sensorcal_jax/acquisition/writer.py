"""The event server's writer thread (see :mod:`sensorcal_jax.acquisition.server`): the only thread that
writes the database.  It commits whatever events are waiting in one transaction (group commit: one fsync
for many events), runs the other storage calls in order, keeps the heartbeat, and hands each result back
to the event loop, where the acknowledgements go out."""

from __future__ import annotations

import asyncio
import logging
import queue
import threading
import time
from collections.abc import Callable

from .store import EventStore

log = logging.getLogger("sensorcal_jax.acquisition.server")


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

    def submit_refused(self, client_id: str, reason: str, callback: Callable[[bool], None]) -> None:
        """Count an event the server refused for ``client_id`` (grouped with the others waiting);
        ``callback(counted)`` once the count is committed (False: it could not be)."""
        self.q.put(("refused", (client_id, reason), callback))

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

    def _count_refused(self, items: list) -> None:
        """Commit the refusals waiting, ``((client, reason), callback)``, as one count per client."""
        if not items:
            return
        refused: dict[str, tuple[int, str]] = {}
        for (client, reason), _ in items:
            refused[client] = (refused.get(client, (0, ""))[0] + 1, reason)
        ok = self.failed is None
        if ok:
            try:
                self.store.count_refused(refused)
            except Exception as e:
                log.error("storage call failed: %s", e)
                ok = False
        for _, cb in items:
            self._done(cb, ok)

    def _commit_events(self, evs: list) -> None:
        """Insert the events waiting in one transaction, then hand each its result (None: not stored)."""
        if not evs:
            return
        if self.failed is not None:
            for _, _, cb in evs:
                self._done(cb, None)
            return
        try:
            new = self.store.insert_events([row for _, row, _ in evs])
        except Exception as e:  # disk full, I/O error: never ack
            log.error("storage failure, events are not acknowledged: %s", e)
            self.failed = e
            for _, _, cb in evs:
                self._done(cb, None)
            return
        self.n_commits += 1
        for (_, _, cb), ok in zip(evs, new):
            if ok:
                self.n_stored += 1
            else:
                self.n_duplicates += 1
            self._done(cb, ok)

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
            # the calls first: a client's row (client_connected) exists before its events and refusals count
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
            # refusals before events: an ERR goes out before the ACKs of the events after it
            self._count_refused([(arg, cb) for kind, arg, cb in batch if kind == "refused"])
            self._commit_events([b for b in batch if b[0] == "ev"])
            now = time.time()
            if self.failed is None and (now - last_hb >= 1.0 or stopping):
                try:
                    self.store.heartbeat(now, running=not stopping)
                except Exception as e:
                    log.error("heartbeat failed: %s", e)
                last_hb = now
            if stopping and self.q.empty():
                return
