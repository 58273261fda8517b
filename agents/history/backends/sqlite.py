"""The SQLite history backend (stdlib ``sqlite3``, WAL, one writer connection and one reader per thread).

Migration 2 adds the quarantine table (rows the store could not take, with the reason); migration 3 gives
every pose and event its room (``""`` for the rows already stored) and makes context and floor events unique per
room (each room's context agent counts on its own), an object's rows staying unique on ``(object, seq)``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sqlite3
import threading
from collections.abc import Sequence
from typing import Any

from roomsense.agents.history import quarantine
from roomsense.agents.history.errors import BackendError, StorageError
from roomsense.agents.history.records import EventRow, PoseRow
from roomsense.agents.runtime.errors import DatabaseError
from roomsense.agents.runtime.sqlite import (
    FileIdentity,
    file_problem,
    is_storage_error,
    migrate,
    open_sqlite,
    sqlite_path,
)

from .base import Problem, Reopened, SqlHistoryBackend

MIGRATIONS = [
    """
    CREATE TABLE poses (
        object    TEXT    NOT NULL,
        seq       INTEGER NOT NULL,
        t_obs     REAL    NOT NULL,
        t_arr     REAL    NOT NULL,
        x         REAL    NOT NULL,
        y         REAL    NOT NULL,
        heading   REAL,
        sigma_xy  REAL    NOT NULL,
        estimator TEXT    NOT NULL,
        payload   BLOB    NOT NULL,
        PRIMARY KEY (object, seq)
    );
    CREATE INDEX poses_trajectory ON poses (object, t_obs, x, y, heading, seq);
    CREATE TABLE events (
        stream  TEXT    NOT NULL,
        source  TEXT    NOT NULL,
        object  TEXT    NOT NULL,
        seq     INTEGER NOT NULL,
        kind    TEXT    NOT NULL,
        t_obs   REAL    NOT NULL,
        t_arr   REAL    NOT NULL,
        ref     TEXT,
        payload BLOB    NOT NULL,
        PRIMARY KEY (stream, source, object, seq)
    );
    CREATE INDEX events_object_time ON events (object, t_obs);
    CREATE INDEX events_kind_time ON events (kind, t_obs);
    """,
    """
    CREATE TABLE quarantine (
        id      INTEGER PRIMARY KEY AUTOINCREMENT,
        at      REAL    NOT NULL,
        stream  TEXT    NOT NULL,
        source  TEXT    NOT NULL,
        object  TEXT    NOT NULL,
        seq     TEXT    NOT NULL,
        arrival REAL,
        size    INTEGER NOT NULL,
        payload BLOB    NOT NULL,
        reason  TEXT    NOT NULL
    );
    """,
    """
    ALTER TABLE poses ADD COLUMN room TEXT NOT NULL DEFAULT '';
    DROP INDEX poses_trajectory;
    CREATE INDEX poses_trajectory ON poses (object, t_obs, x, y, heading, seq, room);
    CREATE TABLE events_of_rooms (
        stream  TEXT    NOT NULL,
        source  TEXT    NOT NULL,
        object  TEXT    NOT NULL,
        seq     INTEGER NOT NULL,
        kind    TEXT    NOT NULL,
        t_obs   REAL    NOT NULL,
        t_arr   REAL    NOT NULL,
        ref     TEXT,
        payload BLOB    NOT NULL,
        room    TEXT    NOT NULL DEFAULT ''
    );
    INSERT INTO events_of_rooms SELECT stream, source, object, seq, kind, t_obs, t_arr, ref, payload, '' FROM events;
    DROP TABLE events;
    ALTER TABLE events_of_rooms RENAME TO events;
    CREATE UNIQUE INDEX events_object_seq ON events (object, seq, source) WHERE stream = 'object';
    CREATE UNIQUE INDEX events_room_seq ON events (stream, room, source, object, seq) WHERE stream <> 'object';
    CREATE INDEX events_object_time ON events (object, t_obs);
    CREATE INDEX events_kind_time ON events (kind, t_obs);
    """,
]

_INSERT_POSE = (
    "INSERT OR IGNORE INTO poses (object, seq, t_obs, t_arr, x, y, heading, sigma_xy, estimator, payload, room)"
    " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
)
_INSERT_EVENT = (
    "INSERT OR IGNORE INTO events (stream, source, object, seq, kind, t_obs, t_arr, ref, payload, room)"
    " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
)
_INSERT_QUARANTINE = (
    "INSERT INTO quarantine (at, stream, source, object, seq, arrival, size, payload, reason)"
    " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)"
)
_PRUNE_QUARANTINE = "DELETE FROM quarantine WHERE id <= (SELECT MAX(id) FROM quarantine) - ?"

log = logging.getLogger(__name__)


class _Checkpointer:
    """Copies the WAL into the database on a connection and a thread of its own, after writes."""

    def __init__(self, path: str, every_s: float) -> None:
        self.path = path
        self.every_s = every_s
        self.conn = open_sqlite(path)
        self.written = threading.Event()
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="history-checkpoint", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while True:
            self.written.wait()
            if self._closing.is_set():
                return
            self.written.clear()
            try:
                self.conn.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchall()
            except sqlite3.Error as exc:
                log.warning("%s: WAL checkpoint failed (retried after the next write): %s", self.path, exc)
            if self._closing.wait(self.every_s):
                return

    def stop(self) -> None:
        self._closing.set()
        self.written.set()
        self._thread.join(10.0)
        self.conn.close()


class SqliteBackend(SqlHistoryBackend):
    """Writes commit to the WAL only; a thread of the backend copies the WAL into the database (checkpoints).

    SQLite would checkpoint inside the commit that fills the WAL, on the
    writer's time; on its own connection and thread the copy runs beside
    the writes (SQLite works without the interpreter lock meanwhile).

    The file's identity (device, inode) is kept from the open: :meth:`problem`
    tells a deleted, replaced or no longer writable file, :meth:`reopen` opens
    what the path names now (creating it, with the migrations, when it is gone).
    """

    trajectory_source = "poses INDEXED BY poses_trajectory"
    checkpoint_every_s = 0.25

    def __init__(self, url: str, *, synchronous: str = "NORMAL") -> None:
        self.url = url
        self.path = sqlite_path(url)
        self.synchronous = synchronous
        if self.path == ":memory:":
            raise BackendError("the history store needs a file database, not :memory: (readers use their own link)")
        super().__init__()
        self._writer: sqlite3.Connection | None = None
        self._checkpointer: _Checkpointer | None = None
        self.open_error = ""
        """Why the last reopen failed (empty while the database is open)."""
        self._open()

    def _open(self) -> None:
        writer = open_sqlite(self.path, synchronous=self.synchronous)
        try:
            migrate(writer, MIGRATIONS)
            writer.execute("PRAGMA wal_autocheckpoint=0")
            identity = FileIdentity.of(self.path)
            checkpointer = _Checkpointer(self.path, self.checkpoint_every_s)
        except BaseException:
            writer.close()
            raise
        self.identity = identity
        self._writer = writer
        self._checkpointer = checkpointer
        self.open_error = ""

    def _shut(self) -> None:
        """Close every connection (checkpointer, readers, writer); the caller holds the write lock and the gate."""
        checkpointer, self._checkpointer = self._checkpointer, None
        if checkpointer is not None:
            checkpointer.stop()
        self._close_readers()
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.close()

    def close(self) -> None:
        with self._write_lock, self._gate.alone():
            self._shut()

    # ---------------------------------------------------------------- health

    def problem(self) -> Problem | None:
        if self._writer is None:
            return Problem("unopened", f"the database {self.path} could not be opened again: {self.open_error}")
        found = file_problem(self.path, self.identity)
        return None if found is None else Problem(found.kind, found.text)

    def reopen(self) -> Reopened:
        """Close every connection and open what ``path`` names now, creating it when it is gone.

        Returns the row counts the database left behind held (read through the still open
        connection of a deleted file); what is open now is taken for another database.
        """
        with self._write_lock, self._gate.alone():
            left: dict[str, int] = {}
            if self._writer is not None:
                try:
                    left = {
                        table: self._writer.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0]
                        for table in ("poses", "events")
                    }
                except sqlite3.Error as exc:
                    log.warning("%s: counting the rows of the database left behind failed: %s", self.path, exc)
            self._shut()
            if not os.path.exists(self.path):
                for stale in (f"{self.path}-wal", f"{self.path}-shm"):  # the deleted database's, not a new one's
                    with contextlib.suppress(FileNotFoundError):
                        os.remove(stale)
            try:
                self._open()
            except (DatabaseError, sqlite3.Error, OSError) as exc:
                self.open_error = str(exc)
                raise BackendError(f"{self.path}: cannot open the database again: {exc}") from exc
            # Always another database as far as the store knows: a new file may even get the old inode's number.
            return Reopened(fresh=True, left_behind=left)

    # ---------------------------------------------------------------- the driver's part

    def _where(self) -> str:
        return self.path

    def _connect_reader(self) -> sqlite3.Connection:
        return open_sqlite(self.path)

    def _fetch(self, conn: Any, sql: str, params: Sequence[Any]) -> list[tuple[Any, ...]]:
        return conn.execute(sql, params).fetchall()

    def _conn(self) -> sqlite3.Connection:
        if self._writer is None:
            raise StorageError(f"{self.path}: the database is not open ({self.open_error or 'closed'})")
        return self._writer

    def _begin(self) -> None:
        self._conn().execute("BEGIN")

    def _commit(self) -> None:
        self._conn().execute("COMMIT")
        if self._checkpointer is not None:
            self._checkpointer.written.set()

    def _rollback(self) -> None:
        conn = self._writer
        if conn is not None and conn.in_transaction:
            conn.execute("ROLLBACK")

    def _savepoint(self, command: str) -> None:
        self._conn().execute(command)

    def _insert(self, poses: Sequence[PoseRow], events: Sequence[EventRow]) -> int:
        conn = self._conn()
        before = conn.total_changes
        if poses:
            conn.executemany(_INSERT_POSE, poses)
        if events:
            conn.executemany(_INSERT_EVENT, events)
        return conn.total_changes - before

    def _insert_quarantine(self, records: Sequence[quarantine.QuarantineRecord]) -> None:
        conn = self._conn()
        conn.executemany(_INSERT_QUARANTINE, records)
        conn.execute(_PRUNE_QUARANTINE, (quarantine.KEEP,))

    def _is_storage_error(self, exc: BaseException) -> bool:
        return isinstance(exc, StorageError) or is_storage_error(exc)
