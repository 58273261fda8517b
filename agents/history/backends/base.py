"""The storage interface of the history store, and what its SQL backends share: reads, and a write that cannot wedge.

A write is one transaction. Rows :func:`~roomsense.agents.history.records.row_problem`
refuses are quarantined in the same transaction; if the database itself refuses a
row (a constraint, a value its driver cannot bind), the transaction is rolled back
and the batch written again one row at a time, each in a savepoint, so that row
is quarantined with the database's reason and the others commit. Only when the
database cannot take writes at all (full, read-only, I/O, unreachable) does
``write`` raise, a :class:`~roomsense.agents.history.errors.StorageError`, and the
batch is the caller's to keep and try again.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from typing import Any, NamedTuple

from roomsense.agents.history import quarantine
from roomsense.agents.history.errors import StorageError
from roomsense.agents.history.quarantine import Refused
from roomsense.agents.history.records import EventRow, PoseRow, Row, screen

INTERVAL_KINDS = ("zone-entered", "zone-left", "object-lost", "object-left-room")
"""The context events that open and close zone intervals (a lost object, or one that left the room, is in none of
the room's zones any more)."""

Rooms = Sequence[str] | None
"""The rooms a read is about (their rows only), or ``None`` for every row whatever its room."""

log = logging.getLogger(__name__)


class WriteResult(NamedTuple):
    """What one write did with its rows."""

    inserted: int
    """New rows stored."""
    duplicates: int
    """Rows the database already held (a replay, a backfill of what came live)."""
    quarantined: int
    """Rows set aside in the quarantine table, each with its reason."""


class Problem(NamedTuple):
    """What is wrong with a backend's database: ``kind`` (``deleted``, ``replaced``, ``unwritable``,
    ``unopened``, ``unreachable``) and a sentence for people."""

    kind: str
    text: str


class Reopened(NamedTuple):
    """What :meth:`HistoryBackend.reopen` did."""

    fresh: bool
    """The database now open is not the one written before (deleted and recreated, or replaced)."""
    left_behind: dict[str, int]
    """Row counts of the database no longer used (empty when they could not be read, or nothing was left)."""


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
    def write(self, rows: Sequence[object]) -> WriteResult:
        """Store the rows in one transaction; rows already stored are skipped, rows that cannot be stored are
        quarantined. Raises :class:`~roomsense.agents.history.errors.StorageError` when the database cannot take
        writes (nothing of the batch is then stored)."""

    def problem(self) -> Problem | None:
        """What is wrong with the database right now (checked every ``[history] health_check_s``); None: nothing."""
        return None

    def reopen(self) -> Reopened:
        """Open the database again (recreating a deleted one, with its migrations)."""
        return Reopened(fresh=False, left_behind={})

    @abstractmethod
    def quarantined(self, limit: int) -> list[tuple[Any, ...]]:
        """The latest quarantined rows, newest first: ``(id, at, stream, source, object, seq, arrival, size,
        payload, reason)``."""

    @abstractmethod
    def last_seqs(self) -> dict[str, int]:
        """The highest sequence number stored per object (poses and object events together)."""

    @abstractmethod
    def seqs(self, object_id: str) -> list[int]:
        """Every sequence number stored for the object's own streams, ascending (duplicates would repeat)."""

    @abstractmethod
    def trajectory(
        self, object_id: str, start: float, end: float, limit: int, *, rooms: Rooms = None
    ) -> list[tuple[float, float, float, float | None, int, str]]:
        """``(t, x, y, heading, seq, room)`` of the object's poses in ``[start, end]`` (in ``rooms``), in time order."""

    @abstractmethod
    def stored_poses(
        self, object_id: str, start: float, end: float, limit: int, *, rooms: Rooms = None
    ) -> list[tuple[bytes, str]]:
        """The stored JSON of the same poses, each with its room."""

    def trajectory_payloads(self, object_id: str, start: float, end: float, limit: int) -> list[bytes]:
        """The stored JSON of the object's poses in ``[start, end]``, whichever room they are in."""
        return [payload for payload, _ in self.stored_poses(object_id, start, end, limit)]

    @abstractmethod
    def located_at(self, object_id: str, t: float, *, rooms: Rooms = None) -> tuple[bytes, str] | None:
        """The JSON of the object's last pose observed at or before ``t`` (in ``rooms``), and its room."""

    def pose_at(self, object_id: str, t: float) -> bytes | None:
        """The JSON of the object's last pose observed at or before ``t``, whichever room it was in."""
        found = self.located_at(object_id, t)
        return None if found is None else found[0]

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
        rooms: Rooms = None,
    ) -> list[tuple[bytes, str]]:
        """The stored JSON of the events in ``[start, end]`` (of one object, or all; in ``rooms``), each with its
        room, in time order."""

    @abstractmethod
    def interval_events(
        self, end: float, *, zone: str | None = None, object_id: str | None = None, rooms: Rooms = None
    ) -> list[tuple[str, str, str | None, float, str]]:
        """``(object, kind, zone, t, room)`` of the context events that open and close zone intervals
        (:data:`INTERVAL_KINDS`; zone-entered and zone-left of ``zone`` only, when given) up to ``end``."""

    @abstractmethod
    def objects(self, *, rooms: Rooms = None) -> list[tuple[str, int, float, float, int]]:
        """``(object, poses, first t, last t, last seq)`` per object with poses (in ``rooms``)."""

    @abstractmethod
    def counts(self) -> dict[str, int]:
        """Row counts per table: ``poses``, ``events``, ``quarantine``."""

    @abstractmethod
    def close(self) -> None: ...


class ReadGate:
    """Lets reads run side by side and a reopen run alone: it waits for the reads in flight, new ones wait for it."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._reading = 0
        self._shut = False

    @contextlib.contextmanager
    def reading(self) -> Iterator[None]:
        with self._cond:
            while self._shut:
                self._cond.wait()
            self._reading += 1
        try:
            yield
        finally:
            with self._cond:
                self._reading -= 1
                self._cond.notify_all()

    @contextlib.contextmanager
    def alone(self, timeout: float = 10.0) -> Iterator[None]:
        with self._cond:
            self._shut = True
            if not self._cond.wait_for(lambda: self._reading == 0, timeout):
                log.warning(
                    "%d reads still run after %.0f s; the database is reopened under them", self._reading, timeout
                )
        try:
            yield
        finally:
            with self._cond:
                self._shut = False
                self._cond.notify_all()


class SqlHistoryBackend(HistoryBackend):
    """The reads and the write of the SQL backends, written once over the same tables.

    Queries are written with ``?`` parameter markers; a backend whose driver wants
    another style translates them in :meth:`_fetch`. Readers get one connection
    per thread, made by :meth:`_connect_reader` (and made again after a reopen);
    ``_writer`` is the one writer connection. A backend supplies the driver's
    transaction and insert statements; :meth:`write` is the same for all.
    """

    trajectory_source = "poses"
    """Where :meth:`trajectory` reads from (a backend may name an index here)."""
    _writer: Any

    def __init__(self) -> None:
        self._local = threading.local()
        self._readers: list[Any] = []
        self._lock = threading.Lock()
        self._generation = 0
        self._gate = ReadGate()
        self._write_lock = threading.RLock()

    # ---------------------------------------------------------------- what a backend supplies

    @abstractmethod
    def _connect_reader(self) -> Any:
        """A new read connection, for the calling thread only."""

    @abstractmethod
    def _fetch(self, conn: Any, sql: str, params: Sequence[Any]) -> list[tuple[Any, ...]]:
        """All rows of ``sql`` (``?`` markers) run on ``conn``."""

    @abstractmethod
    def _begin(self) -> None: ...

    @abstractmethod
    def _commit(self) -> None: ...

    @abstractmethod
    def _rollback(self) -> None:
        """Roll back the writer's transaction, if one is open."""

    @abstractmethod
    def _savepoint(self, command: str) -> None:
        """``SAVEPOINT row``, ``RELEASE row`` or ``ROLLBACK TO row`` on the writer."""

    @abstractmethod
    def _insert(self, poses: Sequence[PoseRow], events: Sequence[EventRow]) -> int:
        """Insert the rows on the writer (inside its transaction), skipping stored ones; how many were new."""

    @abstractmethod
    def _insert_quarantine(self, records: Sequence[quarantine.QuarantineRecord]) -> None:
        """Insert the records into the quarantine table and delete the oldest beyond :data:`quarantine.KEEP`."""

    @abstractmethod
    def _is_storage_error(self, exc: BaseException) -> bool:
        """True when ``exc`` is the database's failure (full, read-only, gone), not one row's fault."""

    @abstractmethod
    def _where(self) -> str:
        """The database as error messages name it (a path, a redacted URL)."""

    # ---------------------------------------------------------------- writing

    def write(self, rows: Sequence[object]) -> WriteResult:
        good, problems = screen(rows)
        refused = [Refused(row, why) for row, why in problems]
        checked = len(refused)
        with self._write_lock:
            try:
                new = self._transaction(good, refused)
            except Exception as exc:
                if self._is_storage_error(exc):
                    raise StorageError(f"{self._where()}: writing {len(rows)} rows failed: {exc}") from exc
                # The database refused a row the check let through: find it, one row at a time.
                new = self._row_by_row(good, refused, exc)
        return WriteResult(new, len(good) - (len(refused) - checked) - new, len(refused))

    def _transaction(self, good: list[Row], refused: list[Refused]) -> int:
        """Insert and quarantine in one transaction; any exception rolls it back before it is raised again."""
        poses, events = split_rows(good)
        try:
            self._begin()
            new = self._insert(poses, events)
            if refused:
                self._quarantine(refused)
            self._commit()
        except BaseException:
            self._rollback_quietly()
            raise
        return new

    def _row_by_row(self, good: list[Row], refused: list[Refused], first: BaseException) -> int:
        log.warning(
            "%s: the database refused a row of a batch (%s); the batch is written one row at a time",
            self._where(),
            first,
        )
        new = 0
        try:
            self._begin()
            for row in good:
                self._savepoint("SAVEPOINT row")
                try:
                    if type(row) is PoseRow:
                        new += self._insert([row], [])
                    else:
                        new += self._insert([], [row])  # type: ignore[list-item]
                except Exception as exc:
                    if self._is_storage_error(exc):
                        raise
                    self._savepoint("ROLLBACK TO row")
                    refused.append(Refused(row, f"the database refused it: {type(exc).__name__}: {exc}"))
                self._savepoint("RELEASE row")
            self._quarantine(refused)
            self._commit()
        except Exception as exc:
            self._rollback_quietly()
            # Past one row's insert nothing is a row's fault: the batch is kept and tried again.
            raise StorageError(f"{self._where()}: writing {len(good)} rows failed: {exc}") from exc
        except BaseException:
            self._rollback_quietly()
            raise
        return new

    def _quarantine(self, refused: list[Refused]) -> None:
        if not refused:
            return
        at = time.time()
        records = [quarantine.record(item, at) for item in refused]
        self._savepoint("SAVEPOINT quarantine")
        try:
            self._insert_quarantine(records)
        except Exception as exc:
            if self._is_storage_error(exc):
                raise
            # The payloads themselves may be what the database refuses (a length limit): keep the rest.
            self._savepoint("ROLLBACK TO quarantine")
            note = f" (its payload is not kept: {exc})"
            self._insert_quarantine([r._replace(payload=b"", reason=r.reason + note) for r in records])
        self._savepoint("RELEASE quarantine")
        for record in records[:5]:
            log.warning("%s: quarantined a row of %s: %s", self._where(), record.object, record.reason)
        if len(refused) > 5:
            log.warning("%s: quarantined %d more rows of the same batch", self._where(), len(refused) - 5)

    def _rollback_quietly(self) -> None:
        try:
            self._rollback()
        except Exception as exc:  # the connection may be gone with the failure itself
            log.debug("%s: rollback failed: %s", self._where(), exc)

    # ---------------------------------------------------------------- reading

    def _bound(self, t: float) -> float:
        """A time bound as the database compares it."""
        return t

    def _rows(self, sql: str, params: Sequence[Any] = ()) -> list[tuple[Any, ...]]:
        """All rows of ``sql`` run on the calling thread's reader (never while the database is reopened)."""
        with self._gate.reading():
            return self._fetch(self._reader(), sql, params)

    def _reader(self) -> Any:
        conn = getattr(self._local, "conn", None)
        if conn is None or getattr(self._local, "generation", -1) != self._generation:
            conn = self._connect_reader()
            self._local.conn = conn
            self._local.generation = self._generation
            with self._lock:
                self._readers.append(conn)
        return conn

    def _close_readers(self) -> None:
        """Close every thread's reader; each thread opens a new one on its next read (call inside the gate)."""
        with self._lock:
            readers, self._readers = self._readers, []
            self._generation += 1
        for conn in readers:
            try:
                conn.close()
            except Exception as exc:
                log.debug("%s: closing a reader failed: %s", self._where(), exc)

    def quarantined(self, limit: int) -> list[tuple[Any, ...]]:
        return self._rows(
            "SELECT id, at, stream, source, object, seq, arrival, size, payload, reason FROM quarantine"
            " ORDER BY id DESC LIMIT ?",
            (limit,),
        )

    def last_seqs(self) -> dict[str, int]:
        rows = self._rows(
            "SELECT object, MAX(seq) FROM (SELECT object, MAX(seq) AS seq FROM poses GROUP BY object"
            " UNION ALL SELECT object, MAX(seq) FROM events WHERE stream = 'object' GROUP BY object) s GROUP BY object"
        )
        return {object_id: seq for object_id, seq in rows}

    def seqs(self, object_id: str) -> list[int]:
        rows = self._rows(
            "SELECT seq FROM poses WHERE object = ?"
            " UNION ALL SELECT seq FROM events WHERE stream = 'object' AND object = ? ORDER BY 1",
            (object_id, object_id),
        )
        return [seq for (seq,) in rows]

    def trajectory(
        self, object_id: str, start: float, end: float, limit: int, *, rooms: Rooms = None
    ) -> list[tuple[float, float, float, float | None, int, str]]:
        where, params = _in_rooms(rooms)
        return self._rows(
            f"SELECT t_obs, x, y, heading, seq, room FROM {self.trajectory_source}"
            f" WHERE object = ? AND t_obs >= ? AND t_obs <= ?{where} ORDER BY t_obs LIMIT ?",
            (object_id, self._bound(start), self._bound(end), *params, limit),
        )

    def stored_poses(
        self, object_id: str, start: float, end: float, limit: int, *, rooms: Rooms = None
    ) -> list[tuple[bytes, str]]:
        where, params = _in_rooms(rooms)
        rows = self._rows(
            "SELECT payload, room FROM poses"
            f" WHERE object = ? AND t_obs >= ? AND t_obs <= ?{where} ORDER BY t_obs LIMIT ?",
            (object_id, self._bound(start), self._bound(end), *params, limit),
        )
        return [(bytes(payload), room) for payload, room in rows]

    def located_at(self, object_id: str, t: float, *, rooms: Rooms = None) -> tuple[bytes, str] | None:
        where, params = _in_rooms(rooms)
        rows = self._rows(
            f"SELECT payload, room FROM poses WHERE object = ? AND t_obs <= ?{where} ORDER BY t_obs DESC LIMIT 1",
            (object_id, self._bound(t), *params),
        )
        return (bytes(rows[0][0]), rows[0][1]) if rows else None

    def events(
        self,
        object_id: str | None,
        start: float,
        end: float,
        *,
        kinds: Sequence[str] = (),
        stream: str | None = None,
        limit: int = 10_000,
        rooms: Rooms = None,
    ) -> list[tuple[bytes, str]]:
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
        in_rooms, room_params = _in_rooms(rooms)
        params.extend(room_params)
        params.append(limit)
        rows = self._rows(
            f"SELECT payload, room FROM events WHERE {' AND '.join(where)}{in_rooms} ORDER BY t_obs, seq LIMIT ?",
            params,
        )
        return [(bytes(payload), room) for payload, room in rows]

    def interval_events(
        self, end: float, *, zone: str | None = None, object_id: str | None = None, rooms: Rooms = None
    ) -> list[tuple[str, str, str | None, float, str]]:
        where = ["stream = 'context'", f"kind IN ({', '.join('?' * len(INTERVAL_KINDS))})", "t_obs <= ?"]
        params: list[Any] = [*INTERVAL_KINDS, self._bound(end)]
        if zone is not None:
            where.append("(kind NOT IN ('zone-entered', 'zone-left') OR ref = ?)")
            params.append(zone)
        if object_id is not None:
            where.append("object = ?")
            params.append(object_id)
        in_rooms, room_params = _in_rooms(rooms)
        params.extend(room_params)
        return self._rows(
            f"SELECT object, kind, ref, t_obs, room FROM events WHERE {' AND '.join(where)}{in_rooms}"
            " ORDER BY t_obs, seq",
            params,
        )

    def objects(self, *, rooms: Rooms = None) -> list[tuple[str, int, float, float, int]]:
        in_rooms, params = _in_rooms(rooms)
        where = f" WHERE {in_rooms[len(' AND ') :]}" if in_rooms else ""
        return self._rows(
            f"SELECT object, COUNT(*), MIN(t_obs), MAX(t_obs), MAX(seq) FROM poses{where} GROUP BY object"
            " ORDER BY object",
            params,
        )

    def counts(self) -> dict[str, int]:
        return {
            "poses": self._rows("SELECT COUNT(*) FROM poses")[0][0],
            "events": self._rows("SELECT COUNT(*) FROM events")[0][0],
            "quarantine": self._rows("SELECT COUNT(*) FROM quarantine")[0][0],
        }

    def close(self) -> None:
        with self._write_lock, self._gate.alone():
            self._close_readers()
            if self._writer is not None:
                self._writer.close()


def _in_rooms(rooms: Rooms) -> tuple[str, list[str]]:
    """`` AND room IN (?, …)`` and its parameters for ``rooms`` (nothing for ``None``, no row for none)."""
    if rooms is None:
        return "", []
    if not rooms:
        return " AND 0 = 1", []
    return f" AND room IN ({', '.join('?' * len(rooms))})", list(rooms)


def split_rows(rows: Sequence[Row]) -> tuple[list[PoseRow], list[EventRow]]:
    """The pose rows and the event rows of a batch, each in batch order."""
    return [row for row in rows if type(row) is PoseRow], [row for row in rows if type(row) is EventRow]
