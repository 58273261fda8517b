"""The SQLite history backend (stdlib ``sqlite3``, WAL, one writer connection and one reader per thread)."""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Sequence

from .backend import INTERVAL_KINDS, HistoryBackend
from .errors import BackendError
from .records import EventRow, PoseRow, Row
from .sqlite import migrate, open_sqlite, sqlite_path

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


class SqliteBackend(HistoryBackend):
    def __init__(self, url: str, *, synchronous: str = "NORMAL") -> None:
        self.url = url
        self.path = sqlite_path(url)
        if self.path == ":memory:":
            raise BackendError("the history store needs a file database, not :memory: (readers use their own link)")
        self._writer = open_sqlite(self.path, synchronous=synchronous)
        migrate(self._writer, MIGRATIONS)
        self._local = threading.local()
        self._readers: list[sqlite3.Connection] = []
        self._lock = threading.Lock()

    def _reader(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = open_sqlite(self.path)
            self._local.conn = conn
            with self._lock:
                self._readers.append(conn)
        return conn

    def write(self, rows: Sequence[Row]) -> int:
        poses = [row for row in rows if type(row) is PoseRow]
        events = [row for row in rows if type(row) is EventRow]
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
        return conn.total_changes - before

    def last_seqs(self) -> dict[str, int]:
        rows = self._reader().execute(
            "SELECT object, MAX(seq) FROM ("
            " SELECT object, MAX(seq) AS seq FROM poses GROUP BY object"
            " UNION ALL SELECT object, MAX(seq) FROM events WHERE stream = 'object' GROUP BY object"
            ") GROUP BY object"
        )
        return {object_id: seq for object_id, seq in rows}

    def seqs(self, object_id: str) -> list[int]:
        rows = self._reader().execute(
            "SELECT seq FROM poses WHERE object = ?"
            " UNION ALL SELECT seq FROM events WHERE stream = 'object' AND source = ? ORDER BY 1",
            (object_id, object_id),
        )
        return [seq for (seq,) in rows]

    def trajectory(
        self, object_id: str, start: float, end: float, limit: int
    ) -> list[tuple[float, float, float, float | None, int]]:
        return (
            self._reader()
            .execute(
                "SELECT t_obs, x, y, heading, seq FROM poses INDEXED BY poses_trajectory"
                " WHERE object = ? AND t_obs >= ? AND t_obs <= ? ORDER BY t_obs LIMIT ?",
                (object_id, start, end, limit),
            )
            .fetchall()
        )

    def trajectory_payloads(self, object_id: str, start: float, end: float, limit: int) -> list[bytes]:
        rows = self._reader().execute(
            "SELECT payload FROM poses WHERE object = ? AND t_obs >= ? AND t_obs <= ? ORDER BY t_obs LIMIT ?",
            (object_id, start, end, limit),
        )
        return [payload for (payload,) in rows]

    def pose_at(self, object_id: str, t: float) -> bytes | None:
        row = (
            self._reader()
            .execute(
                "SELECT payload FROM poses WHERE object = ? AND t_obs <= ? ORDER BY t_obs DESC LIMIT 1", (object_id, t)
            )
            .fetchone()
        )
        return None if row is None else row[0]

    def events(
        self,
        object_id: str | None,
        start: float,
        end: float,
        *,
        kinds: Sequence[str] = (),
        stream: str | None = None,
        limit: int = 10_000,
    ) -> list[bytes]:
        where = ["t_obs >= ?", "t_obs <= ?"]
        params: list[object] = [start, end]
        if object_id is not None:
            where.append("object = ?")
            params.append(object_id)
        if kinds:
            where.append(f"kind IN ({', '.join('?' * len(kinds))})")
            params.extend(kinds)
        if stream is not None:
            where.append("stream = ?")
            params.append(stream)
        params.append(limit)
        rows = self._reader().execute(
            f"SELECT payload FROM events WHERE {' AND '.join(where)} ORDER BY t_obs, seq LIMIT ?", params
        )
        return [payload for (payload,) in rows]

    def interval_events(
        self, end: float, *, zone: str | None = None, object_id: str | None = None
    ) -> list[tuple[str, str, str | None, float]]:
        where = ["stream = 'context'", f"kind IN {INTERVAL_KINDS!r}", "t_obs <= ?"]
        params: list[object] = [end]
        if zone is not None:
            where.append("(kind = 'object-lost' OR ref = ?)")
            params.append(zone)
        if object_id is not None:
            where.append("object = ?")
            params.append(object_id)
        return (
            self._reader()
            .execute(
                f"SELECT object, kind, ref, t_obs FROM events WHERE {' AND '.join(where)} ORDER BY t_obs, seq", params
            )
            .fetchall()
        )

    def objects(self) -> list[tuple[str, int, float, float, int]]:
        return (
            self._reader()
            .execute(
                "SELECT object, COUNT(*), MIN(t_obs), MAX(t_obs), MAX(seq) FROM poses GROUP BY object ORDER BY object"
            )
            .fetchall()
        )

    def counts(self) -> dict[str, int]:
        conn = self._reader()
        return {
            "poses": conn.execute("SELECT COUNT(*) FROM poses").fetchone()[0],
            "events": conn.execute("SELECT COUNT(*) FROM events").fetchone()[0],
        }

    def close(self) -> None:
        with self._lock:
            readers, self._readers = self._readers, []
        for conn in readers:
            conn.close()
        self._writer.close()
