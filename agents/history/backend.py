"""The storage interface of the history store and the URL that picks an implementation."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

from .errors import BackendError
from .records import EventRow, PoseRow, Row

INTERVAL_KINDS = ("zone-entered", "zone-left", "object-lost")


class HistoryBackend(ABC):
    """Durable, idempotent storage of pose and event rows, with the reads the queries need.

    ``write`` may be called from one writer thread; the read methods from any
    thread, concurrently with writes.
    """

    url: str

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


def open_backend(url: str, *, synchronous: str = "NORMAL") -> HistoryBackend:
    """``sqlite:///path`` (stdlib sqlite3) or ``postgresql://…`` (psycopg, the ``postgres`` extra)."""
    if url.startswith(("postgresql://", "postgres://")):
        from .postgres_backend import PostgresBackend

        return PostgresBackend(url)
    if url.startswith("sqlite://") or "://" not in url:
        from .sqlite_backend import SqliteBackend

        return SqliteBackend(url, synchronous=synchronous)
    raise BackendError(f"unknown history database URL {url!r} (use sqlite:///path or postgresql://…)")


__all__ = ["INTERVAL_KINDS", "EventRow", "HistoryBackend", "PoseRow", "Row", "open_backend"]
