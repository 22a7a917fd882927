"""Durable event log: SQLite in WAL mode with ``synchronous=FULL``.

One file holds every event the server ever acknowledged, the clients it has
seen and a heartbeat of the running server.  The server writes through one
:class:`EventStore` owned by its writer thread; ``status``, ``export`` and
``tail`` open the same file read-only while the server runs (WAL allows
concurrent readers).

Schema (version 1)::

    events(id INTEGER PRIMARY KEY, sensor TEXT, seq INTEGER, t REAL, t_recv REAL,
           client TEXT, UNIQUE(sensor, seq))
    clients(client_id TEXT PRIMARY KEY, peer TEXT, connected INTEGER,
            first_seen REAL, last_seen REAL, n_events INTEGER, n_rejected INTEGER,
            n_refused INTEGER, last_refusal TEXT)
    snapshots(sensor TEXT, seq INTEGER, path TEXT, t_recv REAL, PRIMARY KEY(sensor, seq))
    server(key TEXT PRIMARY KEY, value TEXT)       -- pid, address, started, heartbeat

``t`` is the detection time on the server's clock (receipt time minus the age the
client reported), ``t_recv`` the receipt time; both are seconds since the epoch.
A client's ``n_rejected`` counts its refused connections (a wrong token), ``n_refused``
its events the server refused to store (an age over ``--max-age``), ``last_refusal``
the reason of the last one; a file written before these two columns existed gets them
when a server opens it (readers take them as 0 until then).

One writer per database: :class:`EventStore` takes an exclusive ``flock`` on
``<db>.lock`` (holding the writer's pid) for as long as it is open, so a second
server on the same file is refused; :func:`status_report` says ``running`` only while
that lock is held, which a killed server's kernel releases, so ``status`` never names
a dead server as running (the heartbeat age is reported beside it).
"""

from __future__ import annotations

import os
import sqlite3

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock, status falls back on the heartbeat
    fcntl = None
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from .events_format import write_events_file

__all__ = [
    "EventStore",
    "StoredEvent",
    "open_readonly",
    "export_csv",
    "status_report",
    "SCHEMA_VERSION",
    "lock_held",
    "lock_path",
]

SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS events(
    id INTEGER PRIMARY KEY,
    sensor TEXT NOT NULL,
    seq INTEGER NOT NULL,
    t REAL NOT NULL,
    t_recv REAL NOT NULL,
    client TEXT NOT NULL,
    UNIQUE(sensor, seq)
);
CREATE INDEX IF NOT EXISTS events_t ON events(t);
CREATE TABLE IF NOT EXISTS clients(
    client_id TEXT PRIMARY KEY,
    peer TEXT,
    connected INTEGER NOT NULL DEFAULT 0,
    first_seen REAL,
    last_seen REAL,
    n_events INTEGER NOT NULL DEFAULT 0,
    n_rejected INTEGER NOT NULL DEFAULT 0,
    n_refused INTEGER NOT NULL DEFAULT 0,
    last_refusal TEXT
);
CREATE TABLE IF NOT EXISTS snapshots(
    sensor TEXT NOT NULL,
    seq INTEGER NOT NULL,
    path TEXT NOT NULL,
    t_recv REAL NOT NULL,
    PRIMARY KEY(sensor, seq)
);
CREATE TABLE IF NOT EXISTS server(key TEXT PRIMARY KEY, value TEXT);
"""


@dataclass(frozen=True)
class StoredEvent:
    id: int
    sensor: str
    seq: int
    t: float
    t_recv: float
    client: str


def lock_path(db_path: str | os.PathLike) -> str:
    return os.fspath(db_path) + ".lock"


def _acquire_lock(db_path: str) -> int | None:
    """An fd holding the exclusive lock of ``db_path``; ValueError naming the holder when it is taken."""
    if fcntl is None:
        return None
    lp = lock_path(db_path)
    try:
        fd = os.open(lp, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise ValueError(f"cannot create the lock file {lp!r}: {e}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        try:
            holder = os.read(fd, 64).decode("ascii", "replace").strip() or "?"
        finally:
            os.close(fd)
        raise ValueError(
            f"event database {db_path!r} is in use by another server (pid {holder}, lock {lp!r}); "
            "stop that one first, or give this one another --db"
        ) from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


def lock_held(db_path: str | os.PathLike) -> bool | None:
    """Whether a writer (a server) holds ``db_path``'s lock now; None where there are no locks."""
    if fcntl is None:
        return None
    try:
        fd = os.open(lock_path(db_path), os.O_RDONLY)
    except FileNotFoundError:
        return False
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # (closing releases a lock we got)
    return False


class EventStore:
    """Read-write access for the server (one writer thread owns it; one writer per file, see ``lock_held``)."""

    def __init__(self, path: str | os.PathLike):
        self.path = os.fspath(path)
        self._lock_fd = None
        d = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(d):
            raise ValueError(f"database directory {d!r} does not exist")
        files = [self.path, self.path + "-wal", self.path + "-shm", lock_path(self.path)]
        new = [f for f in files if not os.path.exists(f)]
        self._lock_fd = _acquire_lock(self.path)
        try:
            self._open()
        except BaseException:
            db = getattr(self, "db", None)
            if db is not None:
                db.close()
            for f in new:  # what this failed open created (the lock last, still held): nothing left behind
                if os.path.exists(f):
                    os.remove(f)
            self._release()
            raise

    def _release(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def _open(self) -> None:
        try:
            self.db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
            mode = self.db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        except sqlite3.DatabaseError as e:
            raise ValueError(f"{self.path!r} is not an event database: {e}") from None
        if mode.lower() != "wal":
            raise ValueError(f"{self.path!r}: could not enable WAL journal mode (got {mode!r})")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.execute("PRAGMA busy_timeout=5000")
        self.db.executescript(_SCHEMA)
        have = {row[1] for row in self.db.execute("PRAGMA table_info(clients)")}
        for col, decl in (("n_refused", "INTEGER NOT NULL DEFAULT 0"), ("last_refusal", "TEXT")):
            if col not in have:  # a file written before the column existed
                self.db.execute(f"ALTER TABLE clients ADD COLUMN {col} {decl}")
        ver = self.db.execute("PRAGMA user_version").fetchone()[0]
        if ver == 0:
            self.db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
        elif ver != SCHEMA_VERSION:
            raise ValueError(f"{self.path!r} has schema version {ver}, this server writes {SCHEMA_VERSION}")

    # --- events -------------------------------------------------------------------
    def insert_events(self, rows: Sequence[tuple[str, int, float, float, str]]) -> list[bool]:
        """Insert ``(sensor, seq, t, t_recv, client)`` rows in ONE durable transaction.

        Returns, per row, True when it was new and False when ``(sensor, seq)`` was
        already stored (a resend).  When this returns, the rows are on disk.
        """
        cur = self.db.cursor()
        new = []
        cur.execute("BEGIN IMMEDIATE")
        try:
            counts: dict[str, int] = {}
            for sensor, seq, t, t_recv, client in rows:
                cur.execute(
                    "INSERT OR IGNORE INTO events(sensor, seq, t, t_recv, client) VALUES (?,?,?,?,?)",
                    (sensor, seq, t, t_recv, client),
                )
                ok = cur.rowcount == 1
                new.append(ok)
                if ok:
                    counts[client] = counts.get(client, 0) + 1
            for client, n in counts.items():
                cur.execute("UPDATE clients SET n_events = n_events + ? WHERE client_id = ?", (n, client))
            cur.execute("COMMIT")
        except BaseException:
            cur.execute("ROLLBACK")
            raise
        return new

    def insert_snapshot(self, sensor: str, seq: int, path: str, t_recv: float) -> None:
        self.db.execute(
            "INSERT OR REPLACE INTO snapshots(sensor, seq, path, t_recv) VALUES (?,?,?,?)",
            (sensor, seq, path, t_recv),
        )

    # --- clients and server info ----------------------------------------------------
    def client_connected(self, client_id: str, peer: str, now: float) -> None:
        self.db.execute(
            "INSERT INTO clients(client_id, peer, connected, first_seen, last_seen) VALUES (?,?,1,?,?) "
            "ON CONFLICT(client_id) DO UPDATE SET peer=excluded.peer, connected=connected+1, "
            "last_seen=excluded.last_seen",
            (client_id, peer, now, now),
        )

    def client_disconnected(self, client_id: str, now: float) -> None:
        self.db.execute(
            "UPDATE clients SET connected=MAX(connected-1, 0), last_seen=? WHERE client_id=?", (now, client_id)
        )

    def client_rejected(self, client_id: str, peer: str, now: float) -> None:
        self.db.execute(
            "INSERT INTO clients(client_id, peer, connected, first_seen, last_seen, n_rejected) VALUES (?,?,0,?,?,1) "
            "ON CONFLICT(client_id) DO UPDATE SET n_rejected=n_rejected+1, last_seen=excluded.last_seen",
            (client_id, peer, now, now),
        )

    def count_refused(self, refused: dict[str, tuple[int, str]]) -> None:
        """Add ``n`` refused events to each client's count, with the ``reason`` of the last, in one transaction."""
        cur = self.db.cursor()
        cur.execute("BEGIN IMMEDIATE")
        try:
            cur.executemany(
                "UPDATE clients SET n_refused = n_refused + ?, last_refusal = ? WHERE client_id = ?",
                [(n, reason, client) for client, (n, reason) in refused.items()],
            )
            cur.execute("COMMIT")
        except BaseException:
            cur.execute("ROLLBACK")
            raise

    def touch_clients(self, client_ids: Iterable[str], now: float) -> None:
        self.db.executemany("UPDATE clients SET last_seen=? WHERE client_id=?", [(now, c) for c in client_ids])

    def server_started(self, info: dict) -> None:
        self.db.execute("UPDATE clients SET connected=0")  # connections of a previous (crashed) run
        self.db.executemany(
            "INSERT OR REPLACE INTO server(key, value) VALUES (?,?)", [(k, str(v)) for k, v in info.items()]
        )

    def heartbeat(self, now: float, running: bool = True) -> None:
        self.db.executemany(
            "INSERT OR REPLACE INTO server(key, value) VALUES (?,?)",
            [("heartbeat", repr(now)), ("running", "1" if running else "0")],
        )

    def close(self) -> None:
        try:
            self.db.close()
        except sqlite3.Error:
            pass
        finally:
            self._release()


def open_readonly(path: str | os.PathLike) -> sqlite3.Connection:
    """Open an event database for reading; a clear error if it is missing or not one."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ValueError(f"event database {path!r} does not exist")
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        db.execute("PRAGMA busy_timeout=5000")
        db.execute("SELECT count(*) FROM events").fetchone()
    except sqlite3.DatabaseError as e:
        raise ValueError(f"{path!r} is not an event database: {e}") from None
    return db


def iter_events(db: sqlite3.Connection, after_id: int = 0, order: str = "id"):
    col = {"id": "id", "time": "t, id"}[order]
    for row in db.execute(
        f"SELECT id, sensor, seq, t, t_recv, client FROM events WHERE id > ? ORDER BY {col}", (after_id,)
    ):
        yield StoredEvent(*row)


def export_csv(
    db_path: str | os.PathLike, out_path: str | os.PathLike, since: float | None = None, until: float | None = None
) -> int:
    """Write the events file (:mod:`~sensorcal_jax.acquisition.events_format`), rows sorted by time.

    ``time`` is the server-clock detection time in seconds since the epoch.  The file
    is written to a temporary name and renamed, so a reader never sees half a file.
    Returns the number of rows.
    """
    db = open_readonly(db_path)
    q = "SELECT t, sensor FROM events"
    cond, args = [], []
    if since is not None:
        cond.append("t >= ?")
        args.append(float(since))
    if until is not None:
        cond.append("t < ?")
        args.append(float(until))
    if cond:
        q += " WHERE " + " AND ".join(cond)
    q += " ORDER BY t, id"
    try:
        return write_events_file(out_path, db.execute(q, args))
    finally:
        db.close()


def status_report(db_path: str | os.PathLike, now: float | None = None) -> dict:
    """What ``server status`` prints: the server, its clients, events per sensor."""
    now = time.time() if now is None else now
    db = open_readonly(db_path)
    try:
        info = dict(db.execute("SELECT key, value FROM server").fetchall())
        hb = float(info["heartbeat"]) if "heartbeat" in info else None
        held = lock_held(db_path)
        if held is None:  # no locks here: the heartbeat alone
            running = info.get("running") == "1" and hb is not None and now - hb < 10.0
        else:  # the lock is the truth: a killed server holds none, whatever its last heartbeat said
            running = held
        have = {row[1] for row in db.execute("PRAGMA table_info(clients)")}
        refused = "n_refused, last_refusal" if "n_refused" in have else "0, NULL"  # (a file from before them)
        clients = [
            dict(
                client_id=c,
                peer=p,
                connected=bool(k) and running,
                first_seen=f,
                last_seen=l,
                n_events=n,
                n_rejected=r,
                n_refused=nr,
                last_refusal=why,
            )
            for c, p, k, f, l, n, r, nr, why in db.execute(
                f"SELECT client_id, peer, connected, first_seen, last_seen, n_events, n_rejected, {refused} "
                "FROM clients ORDER BY client_id"
            )
        ]
        sensors = [
            dict(sensor=s, n_events=n, first=f, last_seen=l)
            for s, n, f, l in db.execute(
                "SELECT sensor, count(*), min(t), max(t) FROM events GROUP BY sensor ORDER BY sensor"
            )
        ]
        total = db.execute("SELECT count(*) FROM events").fetchone()[0]
    finally:
        db.close()
    return dict(
        server=dict(
            running=running,
            pid=info.get("pid"),
            address=info.get("address"),
            started=info.get("started"),
            heartbeat_age_s=None if hb is None else now - hb,
        ),
        n_events=total,
        n_refused=sum(c["n_refused"] for c in clients),
        clients=clients,
        sensors=sensors,
    )
