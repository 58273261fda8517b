"""The PostgreSQL history backend (psycopg 3, the ``postgres`` extra): same tables and queries as SQLite.

The schema is versioned in a table of its own, ``roomsense_schema``: :data:`MIGRATIONS` are applied in order,
each in one transaction with its version, under an advisory lock, so several stores (a building's store and a
room's own) may open one database at the same time. Migration 1 is the first schema (its statements take a
database made before versioning as it is); migration 2 gives every row its room, as SQLite's migration 3 does.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

from roomsense.agents.history import quarantine
from roomsense.agents.history.errors import BackendError, BackendUnavailable, StorageError
from roomsense.agents.history.records import EventRow, PoseRow

from .base import Problem, Reopened, SqlHistoryBackend

log = logging.getLogger(__name__)

SCHEMA_LOCK = 7_406_931_771_542_265_913
"""The advisory lock held while the schema is checked and migrated (any 64-bit number of our own)."""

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
    """
    CREATE TABLE IF NOT EXISTS quarantine (
        id BIGSERIAL PRIMARY KEY, at DOUBLE PRECISION NOT NULL, stream TEXT NOT NULL, source TEXT NOT NULL,
        object TEXT NOT NULL, seq TEXT NOT NULL, arrival DOUBLE PRECISION, size INTEGER NOT NULL,
        payload BYTEA NOT NULL, reason TEXT NOT NULL
    )
    """,
]

ROOMS = [
    "ALTER TABLE poses ADD COLUMN IF NOT EXISTS room TEXT NOT NULL DEFAULT ''",
    "DROP INDEX IF EXISTS poses_trajectory",
    "CREATE INDEX poses_trajectory ON poses (object, t_obs) INCLUDE (x, y, heading, seq, room)",
    "ALTER TABLE events ADD COLUMN IF NOT EXISTS room TEXT NOT NULL DEFAULT ''",
    "ALTER TABLE events DROP CONSTRAINT IF EXISTS events_pkey",
    "CREATE UNIQUE INDEX events_object_seq ON events (object, seq, source) WHERE stream = 'object'",
    "CREATE UNIQUE INDEX events_room_seq ON events (stream, room, source, object, seq) WHERE stream <> 'object'",
]

MIGRATIONS = [SCHEMA, ROOMS]
"""Migration ``i`` (0-based) brings the schema to version ``i + 1``. Never edit an applied one: append."""


_INSERT_POSE = (
    "INSERT INTO poses (object, seq, t_obs, t_arr, x, y, heading, sigma_xy, estimator, payload, room)"
    " VALUES (%s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s) ON CONFLICT DO NOTHING"
)
_INSERT_EVENT = (
    "INSERT INTO events (stream, source, object, seq, kind, t_obs, t_arr, ref, payload, room)"
    " VALUES (%s, %s, %s, %s, %s, %s, %s, %s, %s, %s) ON CONFLICT DO NOTHING"
)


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
        super().__init__()
        self._writer = self._connect_writer()

    def _connect_writer(self) -> Any:
        try:
            writer = self._psycopg.connect(self.url, autocommit=False, connect_timeout=5)
        except self._psycopg.OperationalError as exc:
            raise BackendUnavailable(f"cannot reach PostgreSQL at {self.redacted_url}: {exc}") from exc
        try:
            self._migrate(writer)
        except BaseException:
            writer.close()
            raise
        return writer

    def _migrate(self, writer: Any) -> int:
        """Apply the migrations the database lacks, one transaction each; returns its version."""
        errors = self._psycopg
        known = len(MIGRATIONS)
        while True:
            version = 0
            try:
                with writer.cursor() as cur:
                    cur.execute("SELECT pg_advisory_xact_lock(%s)", (SCHEMA_LOCK,))
                    cur.execute("CREATE TABLE IF NOT EXISTS roomsense_schema (version INTEGER NOT NULL)")
                    cur.execute("SELECT MAX(version) FROM roomsense_schema")
                    version = cur.fetchone()[0] or 0
                    if version >= known:
                        writer.commit()
                        if version > known:
                            raise BackendError(
                                f"{self.redacted_url}: the history schema is version {version}, newer than this"
                                f" program knows ({known}): run the newer roomsense, or give it another database"
                            )
                        return version
                    for statement in MIGRATIONS[version]:
                        cur.execute(statement)
                    cur.execute("DELETE FROM roomsense_schema")
                    cur.execute("INSERT INTO roomsense_schema VALUES (%s)", (version + 1,))
                writer.commit()
            except errors.OperationalError as exc:
                writer.rollback()
                raise BackendUnavailable(f"cannot reach PostgreSQL at {self.redacted_url}: {exc}") from exc
            except errors.Error as exc:
                writer.rollback()
                raise BackendError(
                    f"{self.redacted_url}: migrating the history schema to version {version + 1} failed: {exc}"
                ) from exc
            if version > 0:
                log.info("%s: the history schema is migrated to version %d", self.redacted_url, version + 1)

    @property
    def redacted_url(self) -> str:
        """The URL without its user and password."""
        head, at, tail = self.url.rpartition("@")
        if not at:
            return self.url
        scheme, _, _ = head.partition("://")
        return f"{scheme}://…@{tail}"

    # ---------------------------------------------------------------- health

    def problem(self) -> Problem | None:
        """A writer connection the server closed or broke (a restart, a network cut) is a problem; a ping tells."""
        with self._write_lock:
            writer = self._writer
            if writer is None or writer.closed or writer.broken:
                return Problem("unreachable", f"the connection to {self.redacted_url} is lost")
            try:
                writer.execute("SELECT 1")
                writer.rollback()
            except self._psycopg.Error as exc:
                return Problem("unreachable", f"{self.redacted_url} does not answer: {exc}")
        return None

    def reopen(self) -> Reopened:
        """Connect again (the server's data is the same: nothing is fresh, nothing left behind)."""
        with self._write_lock, self._gate.alone():
            self._close_readers()
            if self._writer is not None:
                try:
                    self._writer.close()
                except self._psycopg.Error as exc:
                    log.debug("%s: closing the lost connection: %s", self.redacted_url, exc)
            self._writer = None
            self._writer = self._connect_writer()
        return Reopened(fresh=False, left_behind={})

    # ---------------------------------------------------------------- the driver's part

    def _where(self) -> str:
        return self.redacted_url

    def _connect_reader(self) -> Any:
        return self._psycopg.connect(self.url, autocommit=True, connect_timeout=5)

    def _fetch(self, conn: Any, sql: str, params: Sequence[Any]) -> list[tuple[Any, ...]]:
        """psycopg takes ``%s`` parameter markers; the shared queries hold no other ``?`` or ``%``."""
        with conn.cursor() as cur:
            cur.execute(sql.replace("?", "%s"), params)
            return cur.fetchall()

    def _bound(self, t: float) -> float:
        """PostgreSQL takes 'Infinity' too, but a bounded number keeps the index range plain."""
        return max(-1e300, min(1e300, t))

    def _conn(self) -> Any:
        if self._writer is None:
            raise StorageError(f"{self.redacted_url}: not connected")
        return self._writer

    def _begin(self) -> None:
        self._conn()  # psycopg opens the transaction with the first statement

    def _commit(self) -> None:
        self._conn().commit()

    def _rollback(self) -> None:
        if self._writer is not None and not self._writer.closed:
            self._writer.rollback()

    def _savepoint(self, command: str) -> None:
        self._conn().execute(command)

    def _insert(self, poses: Sequence[PoseRow], events: Sequence[EventRow]) -> int:
        new = 0
        with self._conn().cursor() as cur:
            if poses:
                cur.executemany(_INSERT_POSE, poses)
                new += max(cur.rowcount, 0)
            if events:
                cur.executemany(_INSERT_EVENT, events)
                new += max(cur.rowcount, 0)
        return new

    def _insert_quarantine(self, records: Sequence[quarantine.QuarantineRecord]) -> None:
        with self._conn().cursor() as cur:
            cur.executemany(
                "INSERT INTO quarantine (at, stream, source, object, seq, arrival, size, payload, reason)"
                " VALUES (%s, %s, %s, %s, %s, %s, %s, %s, %s)",
                records,
            )
            cur.execute("DELETE FROM quarantine WHERE id <= (SELECT MAX(id) FROM quarantine) - %s", (quarantine.KEEP,))

    def _is_storage_error(self, exc: BaseException) -> bool:
        """Lost connections, a full disk, server trouble are the database's; data and constraint errors a row's."""
        if isinstance(exc, StorageError | OSError | MemoryError):
            return True
        errors = self._psycopg
        if isinstance(exc, errors.DataError | errors.IntegrityError):
            return False
        if isinstance(exc, errors.ProgrammingError):
            return exc.sqlstate is not None  # a value psycopg cannot adapt has none; a missing table has one
        return isinstance(exc, errors.Error)
