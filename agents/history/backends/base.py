"""The storage interface of the history store, and the reads its SQL backends share."""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

from roomsense.agents.history.records import EventRow, PoseRow, Row

INTERVAL_KINDS = ("zone-entered", "zone-left", "object-lost")
"""The context events that open and close zone intervals."""


class HistoryBackend(ABC):
    """Durable, idempotent storage of pose and event rows, with the reads the queries need.

    ``write`` may be called from one writer thread at a time; the read methods
    from any thread, concurrently with writes.
    """

    url: str
    """The URL the backend was opened with."""

    @property
    def redacted_url(self) -> str:
        """The URL as it may be shown in logs and messages (no credentials)."""
        return self.url

    @abstractmethod
    def write(self, rows: Sequence[Row]) -> int:
        """Store the rows in one transaction; rows already stored are skipped. Returns how many were new."""

    @abstractmethod
    def last_seqs(self) -> dict[str, int]:
        """The highest sequence number stored per object (poses and object events together)."""

    @abstractmethod
    def seqs(self, object_id: str) -> list[int]:
        """Every sequence number stored for the object's own streams, ascending (duplicates would repeat)."""

    @abstractmethod
    def trajectory(
        self, object_id: str, start: float, end: float, limit: int
    ) -> list[tuple[float, float, float, float | None, int]]:
        """``(t, x, y, heading, seq)`` of the object's poses in ``[start, end]``, in time order."""

    @abstractmethod
    def trajectory_payloads(self, object_id: str, start: float, end: float, limit: int) -> list[bytes]:
        """The stored JSON of the same poses."""

    @abstractmethod
    def pose_at(self, object_id: str, t: float) -> bytes | None:
        """The JSON of the object's last pose observed at or before ``t``."""

    @abstractmethod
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
        """The stored JSON of the events in ``[start, end]`` (of one object, or all), in time order."""

    @abstractmethod
    def interval_events(
        self, end: float, *, zone: str | None = None, object_id: str | None = None
    ) -> list[tuple[str, str, str | None, float]]:
        """``(object, kind, zone, t)`` of zone-entered/zone-left (for ``zone``) and object-lost up to ``end``."""

    @abstractmethod
    def objects(self) -> list[tuple[str, int, float, float, int]]:
        """``(object, poses, first t, last t, last seq)`` per object with poses."""

    @abstractmethod
    def counts(self) -> dict[str, int]:
        """Row counts per table."""

    @abstractmethod
    def close(self) -> None: ...


class SqlHistoryBackend(HistoryBackend):
    """The reads of the SQL backends, written once over the same two tables.

    Queries are written with ``?`` parameter markers; a backend whose driver wants
    another style translates them in :meth:`_rows`. Readers get one connection
    per thread, made by :meth:`_connect_reader`; ``_writer`` is the one writer
    connection.
    """

    trajectory_source = "poses"
    """Where :meth:`trajectory` reads from (a backend may name an index here)."""
    _writer: Any

    def __init__(self) -> None:
        self._local = threading.local()
        self._readers: list[Any] = []
        self._lock = threading.Lock()

    @abstractmethod
    def _connect_reader(self) -> Any:
        """A new read connection, for the calling thread only."""

    @abstractmethod
    def _rows(self, sql: str, params: Sequence[Any] = ()) -> list[tuple[Any, ...]]:
        """All rows of ``sql`` run on the calling thread's reader."""

    def _bound(self, t: float) -> float:
        """A time bound as the database compares it."""
        return t

    def _reader(self) -> Any:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = self._connect_reader()
            self._local.conn = conn
            with self._lock:
                self._readers.append(conn)
        return conn

    def last_seqs(self) -> dict[str, int]:
        rows = self._rows(
            "SELECT object, MAX(seq) FROM (SELECT object, MAX(seq) AS seq FROM poses GROUP BY object"
            " UNION ALL SELECT object, MAX(seq) FROM events WHERE stream = 'object' GROUP BY object) s GROUP BY object"
        )
        return {object_id: seq for object_id, seq in rows}

    def seqs(self, object_id: str) -> list[int]:
        rows = self._rows(
            "SELECT seq FROM poses WHERE object = ?"
            " UNION ALL SELECT seq FROM events WHERE stream = 'object' AND source = ? ORDER BY 1",
            (object_id, object_id),
        )
        return [seq for (seq,) in rows]

    def trajectory(
        self, object_id: str, start: float, end: float, limit: int
    ) -> list[tuple[float, float, float, float | None, int]]:
        return self._rows(
            f"SELECT t_obs, x, y, heading, seq FROM {self.trajectory_source}"
            " WHERE object = ? AND t_obs >= ? AND t_obs <= ? ORDER BY t_obs LIMIT ?",
            (object_id, self._bound(start), self._bound(end), limit),
        )

    def trajectory_payloads(self, object_id: str, start: float, end: float, limit: int) -> list[bytes]:
        rows = self._rows(
            "SELECT payload FROM poses WHERE object = ? AND t_obs >= ? AND t_obs <= ? ORDER BY t_obs LIMIT ?",
            (object_id, self._bound(start), self._bound(end), limit),
        )
        return [bytes(payload) for (payload,) in rows]

    def pose_at(self, object_id: str, t: float) -> bytes | None:
        rows = self._rows(
            "SELECT payload FROM poses WHERE object = ? AND t_obs <= ? ORDER BY t_obs DESC LIMIT 1", (object_id, t)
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
        where = ["t_obs >= ?", "t_obs <= ?"]
        params: list[Any] = [self._bound(start), self._bound(end)]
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
        rows = self._rows(f"SELECT payload FROM events WHERE {' AND '.join(where)} ORDER BY t_obs, seq LIMIT ?", params)
        return [bytes(payload) for (payload,) in rows]

    def interval_events(
        self, end: float, *, zone: str | None = None, object_id: str | None = None
    ) -> list[tuple[str, str, str | None, float]]:
        where = ["stream = 'context'", f"kind IN ({', '.join('?' * len(INTERVAL_KINDS))})", "t_obs <= ?"]
        params: list[Any] = [*INTERVAL_KINDS, self._bound(end)]
        if zone is not None:
            where.append("(kind = 'object-lost' OR ref = ?)")
            params.append(zone)
        if object_id is not None:
            where.append("object = ?")
            params.append(object_id)
        return self._rows(
            f"SELECT object, kind, ref, t_obs FROM events WHERE {' AND '.join(where)} ORDER BY t_obs, seq", params
        )

    def objects(self) -> list[tuple[str, int, float, float, int]]:
        return self._rows(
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


def split_rows(rows: Sequence[Row]) -> tuple[list[PoseRow], list[EventRow]]:
    """The pose rows and the event rows of a batch, each in batch order."""
    return [row for row in rows if type(row) is PoseRow], [row for row in rows if type(row) is EventRow]
