"""The client's outbox (see :mod:`sensorcal_jax.acquisition.client`): the events not yet acknowledged and the
per-sensor sequence counters, in an SQLite file (WAL mode, ``synchronous=NORMAL``: it survives the client
process being killed) or, without a file, in memory."""

from __future__ import annotations

import os
import sqlite3
import threading
import time

__all__ = ["Outbox"]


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
