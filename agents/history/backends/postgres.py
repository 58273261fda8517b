"""The PostgreSQL history backend (psycopg 3, the ``postgres`` extra): same tables and queries as SQLite."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from roomsense.agents.history.errors import BackendError, BackendUnavailable
from roomsense.agents.history.records import Row

from .base import SqlHistoryBackend, split_rows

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


class PostgresBackend(SqlHistoryBackend):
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
            raise BackendUnavailable(f"cannot reach PostgreSQL at {self.redacted_url}: {exc}") from exc
        super().__init__()

    @property
    def redacted_url(self) -> str:
        """The URL without its user and password."""
        head, at, tail = self.url.rpartition("@")
        if not at:
            return self.url
        scheme, _, _ = head.partition("://")
        return f"{scheme}://…@{tail}"

    def _connect_reader(self) -> Any:
        return self._psycopg.connect(self.url, autocommit=True, connect_timeout=5)

    def _rows(self, sql: str, params: Sequence[Any] = ()) -> list[tuple[Any, ...]]:
        """psycopg takes ``%s`` parameter markers; the shared queries hold no other ``?`` or ``%``."""
        with self._reader().cursor() as cur:
            cur.execute(sql.replace("?", "%s"), params)
            return cur.fetchall()

    def _bound(self, t: float) -> float:
        """PostgreSQL takes 'Infinity' too, but a bounded number keeps the index range plain."""
        return max(-1e300, min(1e300, t))

    def write(self, rows: Sequence[Row]) -> int:
        poses, events = split_rows(rows)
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
            raise BackendError(f"{self.redacted_url}: writing {len(rows)} rows failed: {exc}") from exc
        return new
