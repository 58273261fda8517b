"""The PostgreSQL history backend (psycopg 3, the ``postgres`` extra): same tables and queries as SQLite."""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

from .backend import INTERVAL_KINDS, HistoryBackend
from .errors import BackendError, BackendUnavailable
from .records import EventRow, PoseRow, Row

SCHEMA = [
    """
    CREATE TABLE IF NOT EXISTS poses (
        object TEXT NOT NULL, seq BIGINT NOT NULL, t_obs DOUBLE PRECISION NOT NULL,
        t_arr DOUBLE PRECISION NOT NULL, x DOUBLE PRECISION NOT NULL, y DOUBLE PRECISION NOT NULL,
        heading DOUBLE PRECISION, sigma_xy DOUBLE PRECISION NOT NULL, estimator TEXT NOT NULL,
        payload BYTEA NOT NULL, PRIMARY KEY (object, seq)
    )
    """,
    "CREATE INDEX IF NOT EXISTS poses_trajectory ON poses (object, t_obs) INCLUDE (x, y, heading, seq)",
    """
    CREATE TABLE IF NOT EXISTS events (
        stream TEXT NOT NULL, source TEXT NOT NULL, object TEXT NOT NULL, seq BIGINT NOT NULL,
        kind TEXT NOT NULL, t_obs DOUBLE PRECISION NOT NULL, t_arr DOUBLE PRECISION NOT NULL,
        ref TEXT, payload BYTEA NOT NULL, PRIMARY KEY (stream, source, object, seq)
    )
    """,
    "CREATE INDEX IF NOT EXISTS events_object_time ON events (object, t_obs)",
    "CREATE INDEX IF NOT EXISTS events_kind_time ON events (kind, t_obs)",
]


def _psycopg() -> Any:
    try:
        import psycopg
    except ImportError:
        raise BackendUnavailable("the PostgreSQL backend needs psycopg: pip install 'roomsense[postgres]'") from None
    return psycopg


class PostgresBackend(HistoryBackend):
    def __init__(self, url: str) -> None:
        psycopg = _psycopg()
        self.url = url
        self._psycopg = psycopg
        try:
            self._writer = psycopg.connect(url, autocommit=False, connect_timeout=5)
            with self._writer.cursor() as cur:
                for statement in SCHEMA:
                    cur.execute(statement)
            self._writer.commit()
        except psycopg.OperationalError as exc:
            raise BackendUnavailable(f"cannot reach PostgreSQL at {_redact(url)}: {exc}") from exc
        self._local = threading.local()
        self._readers: list[Any] = []
        self._lock = threading.Lock()

    def _reader(self) -> Any:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = self._psycopg.connect(self.url, autocommit=True, connect_timeout=5)
            self._local.conn = conn
            with self._lock:
                self._readers.append(conn)
        return conn

    def _rows(self, sql: str, params: Sequence[Any] = ()) -> list[tuple[Any, ...]]:
        with self._reader().cursor() as cur:
            cur.execute(sql, params)
            return cur.fetchall()

    def write(self, rows: Sequence[Row]) -> int:
        poses = [row for row in rows if type(row) is PoseRow]
        events = [row for row in rows if type(row) is EventRow]
        new = 0
        try:
            with self._writer.cursor() as cur:
                if poses:
                    cur.executemany(
                        "INSERT INTO poses VALUES (%s, %s, %s, %s, %s, %s, %s, %s, %s, %s) ON CONFLICT DO NOTHING",
                        poses,
                    )
                    new += max(cur.rowcount, 0)
                if events:
                    cur.executemany(
                        "INSERT INTO events VALUES (%s, %s, %s, %s, %s, %s, %s, %s, %s) ON CONFLICT DO NOTHING",
                        events,
                    )
                    new += max(cur.rowcount, 0)
            self._writer.commit()
        except self._psycopg.Error as exc:
            self._writer.rollback()
            raise BackendError(f"{_redact(self.url)}: writing {len(rows)} rows failed: {exc}") from exc
        return new

    def last_seqs(self) -> dict[str, int]:
        rows = self._rows(
            "SELECT object, MAX(seq) FROM (SELECT object, MAX(seq) AS seq FROM poses GROUP BY object"
            " UNION ALL SELECT object, MAX(seq) FROM events WHERE stream = 'object' GROUP BY object) s GROUP BY object"
        )
        return {object_id: seq for object_id, seq in rows}

    def seqs(self, object_id: str) -> list[int]:
        rows = self._rows(
            "SELECT seq FROM poses WHERE object = %s"
            " UNION ALL SELECT seq FROM events WHERE stream = 'object' AND source = %s ORDER BY 1",
            (object_id, object_id),
        )
        return [seq for (seq,) in rows]

    def trajectory(
        self, object_id: str, start: float, end: float, limit: int
    ) -> list[tuple[float, float, float, float | None, int]]:
        return self._rows(  # type: ignore[return-value]
            "SELECT t_obs, x, y, heading, seq FROM poses WHERE object = %s AND t_obs >= %s AND t_obs <= %s"
            " ORDER BY t_obs LIMIT %s",
            (object_id, _finite(start), _finite(end), limit),
        )

    def trajectory_payloads(self, object_id: str, start: float, end: float, limit: int) -> list[bytes]:
        rows = self._rows(
            "SELECT payload FROM poses WHERE object = %s AND t_obs >= %s AND t_obs <= %s ORDER BY t_obs LIMIT %s",
            (object_id, _finite(start), _finite(end), limit),
        )
        return [bytes(payload) for (payload,) in rows]

    def pose_at(self, object_id: str, t: float) -> bytes | None:
        rows = self._rows(
            "SELECT payload FROM poses WHERE object = %s AND t_obs <= %s ORDER BY t_obs DESC LIMIT 1", (object_id, t)
        )
        return bytes(rows[0][0]) if rows else None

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
        where = ["t_obs >= %s", "t_obs <= %s"]
        params: list[Any] = [_finite(start), _finite(end)]
        if object_id is not None:
            where.append("object = %s")
            params.append(object_id)
        if kinds:
            where.append("kind = ANY(%s)")
            params.append(list(kinds))
        if stream is not None:
            where.append("stream = %s")
            params.append(stream)
        params.append(limit)
        rows = self._rows(
            f"SELECT payload FROM events WHERE {' AND '.join(where)} ORDER BY t_obs, seq LIMIT %s", params
        )
        return [bytes(payload) for (payload,) in rows]

    def interval_events(
        self, end: float, *, zone: str | None = None, object_id: str | None = None
    ) -> list[tuple[str, str, str | None, float]]:
        where = ["stream = 'context'", "kind = ANY(%s)", "t_obs <= %s"]
        params: list[Any] = [list(INTERVAL_KINDS), _finite(end)]
        if zone is not None:
            where.append("(kind = 'object-lost' OR ref = %s)")
            params.append(zone)
        if object_id is not None:
            where.append("object = %s")
            params.append(object_id)
        return self._rows(  # type: ignore[return-value]
            f"SELECT object, kind, ref, t_obs FROM events WHERE {' AND '.join(where)} ORDER BY t_obs, seq", params
        )

    def objects(self) -> list[tuple[str, int, float, float, int]]:
        return self._rows(  # type: ignore[return-value]
            "SELECT object, COUNT(*), MIN(t_obs), MAX(t_obs), MAX(seq) FROM poses GROUP BY object ORDER BY object"
        )

    def counts(self) -> dict[str, int]:
        return {
            "poses": self._rows("SELECT COUNT(*) FROM poses")[0][0],
            "events": self._rows("SELECT COUNT(*) FROM events")[0][0],
        }

    def close(self) -> None:
        with self._lock:
            readers, self._readers = self._readers, []
        for conn in readers:
            conn.close()
        self._writer.close()


def _finite(value: float) -> float:
    """PostgreSQL takes 'Infinity' too, but a bounded number keeps the index range plain."""
    return max(-1e300, min(1e300, value))


def _redact(url: str) -> str:
    head, at, tail = url.rpartition("@")
    if not at:
        return url
    scheme, _, _ = head.partition("://")
    return f"{scheme}://…@{tail}"
