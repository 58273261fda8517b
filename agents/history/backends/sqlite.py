"""The SQLite history backend (stdlib ``sqlite3``, WAL, one writer connection and one reader per thread)."""

from __future__ import annotations

import logging
import sqlite3
import threading
from collections.abc import Sequence
from typing import Any

from roomsense.agents.history.errors import BackendError
from roomsense.agents.history.records import Row
from roomsense.agents.runtime.sqlite import migrate, open_sqlite, sqlite_path

from .base import SqlHistoryBackend, split_rows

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
]

_INSERT_POSE = "INSERT OR IGNORE INTO poses VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
_INSERT_EVENT = "INSERT OR IGNORE INTO events VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)"

log = logging.getLogger(__name__)


class SqliteBackend(SqlHistoryBackend):
    """Writes commit to the WAL only; a thread of the backend copies the WAL into the database (checkpoints).

    SQLite would checkpoint inside the commit that fills the WAL, on the
    writer's time; on its own connection and thread the copy runs beside
    the writes (SQLite works without the interpreter lock meanwhile).
    """

    trajectory_source = "poses INDEXED BY poses_trajectory"
    checkpoint_every_s = 0.25

    def __init__(self, url: str, *, synchronous: str = "NORMAL") -> None:
        self.url = url
        self.path = sqlite_path(url)
        if self.path == ":memory:":
            raise BackendError("the history store needs a file database, not :memory: (readers use their own link)")
        self._writer = open_sqlite(self.path, synchronous=synchronous)
        migrate(self._writer, MIGRATIONS)
        super().__init__()
        self._writer.execute("PRAGMA wal_autocheckpoint=0")
        self._checkpointer_conn = open_sqlite(self.path)
        self._written = threading.Event()
        self._closing = threading.Event()
        self._checkpointer = threading.Thread(target=self._checkpoint_loop, name="history-checkpoint", daemon=True)
        self._checkpointer.start()

    def _checkpoint_loop(self) -> None:
        conn = self._checkpointer_conn
        while True:
            self._written.wait()
            if self._closing.is_set():
                return
            self._written.clear()
            try:
                conn.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchall()
            except sqlite3.Error as exc:
                log.warning("%s: WAL checkpoint failed (retried after the next write): %s", self.path, exc)
            if self._closing.wait(self.checkpoint_every_s):
                return

    def close(self) -> None:
        self._closing.set()
        self._written.set()
        self._checkpointer.join(10.0)
        self._checkpointer_conn.close()
        super().close()

    def _connect_reader(self) -> sqlite3.Connection:
        return open_sqlite(self.path)

    def _rows(self, sql: str, params: Sequence[Any] = ()) -> list[tuple[Any, ...]]:
        return self._reader().execute(sql, params).fetchall()

    def write(self, rows: Sequence[Row]) -> int:
        poses, events = split_rows(rows)
        conn = self._writer
        before = conn.total_changes
        try:
            conn.execute("BEGIN")
            if poses:
                conn.executemany(_INSERT_POSE, poses)
            if events:
                conn.executemany(_INSERT_EVENT, events)
            conn.execute("COMMIT")
        except sqlite3.Error as exc:
            if conn.in_transaction:
                conn.execute("ROLLBACK")
            raise BackendError(f"{self.path}: writing {len(rows)} rows failed: {exc}") from exc
        self._written.set()
        return conn.total_changes - before
