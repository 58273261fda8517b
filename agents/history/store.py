"""The store: rows go to the backend in batches, one transaction each; disk trouble is loud and bounded.

* A row the backend cannot take is quarantined by the backend, the rest of its batch commits.
* While the database cannot take writes (a full disk, an I/O error), rows wait in a spool of
  ``[history] spool_rows``; what does not fit is dropped: an object's rows become missing numbers
  again (``on_dropped``), which the backfill asks the object's ring for once writes work again
  (``on_writable``); context and floor events have no ring and are counted as lost.
* Every ``[history] health_check_s`` the backend says what is wrong with its database; a deleted or
  replaced database is opened again (``on_fresh``: the database is another one, put back what the
  rings hold), and what the old one held is said with numbers.
* On close, what could not be written is said with numbers, and what of it the rings still hold.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

from roomsense.agents.runtime import AgentError, BatchWriter

from .backends import HistoryBackend
from .errors import BackendError, StorageError
from .health import Health
from .records import EventRow, PoseRow, Row

log = logging.getLogger(__name__)

FRESH_KINDS = ("deleted", "replaced", "unopened", "unreachable")
"""Problems the store answers by opening the database again."""
DROP_REPORT_EVERY_S = 10.0
CLOSE_TIMEOUT_S = 5.0
"""How long closing tries a database that fails before it says what it could not store."""


def _object_of(row: Row) -> str | None:
    """The object whose ring holds ``row`` (its poses and its own events), else ``None``."""
    if type(row) is PoseRow:
        return row[0]
    if type(row) is EventRow and row.stream == "object":
        return row.object
    return None


class HistoryStore:
    """A :class:`~roomsense.agents.runtime.BatchWriter` in front of a backend, open while its agent runs."""

    def __init__(
        self,
        backend: HistoryBackend,
        *,
        batch_rows: int,
        batch_ms: float,
        spool_rows: int | None = None,
        health_check_s: float = 2.0,
        on_dropped: Callable[[str, list[int]], None] | None = None,
        on_writable: Callable[[], None] | None = None,
        on_fresh: Callable[[], None] | None = None,
    ) -> None:
        self.backend = backend
        self.batch_rows = batch_rows
        self.batch_ms = batch_ms
        self.spool_rows = spool_rows
        self.health_check_s = health_check_s
        self._on_dropped = on_dropped
        self._on_writable = on_writable
        self._on_fresh = on_fresh
        self.health = Health()
        self.inserted = 0
        """Rows the backend stored."""
        self.duplicates = 0
        """Rows it already held (a replay or a backfill of what came live)."""
        self.quarantined = 0
        """Rows it could not take, set aside with their reason."""
        self.dropped_object_rows = 0
        """Object rows dropped from a full spool: asked of the rings again once the database takes writes."""
        self.lost_events = 0
        """Context and floor events dropped from a full spool, or left unwritten at close: no ring holds them."""
        self.reopened = 0
        self._dropped_since_report = 0
        self._reported_drop_at = 0.0
        self._writer: BatchWriter[Row] | None = None
        self._stop_checks = threading.Event()
        self._checker: threading.Thread | None = None

    # ---------------------------------------------------------------- lifetime

    def open(self) -> None:
        if self._writer is not None:
            raise AgentError("the history store is already open")
        self._writer = BatchWriter(
            self._write,
            batch_rows=self.batch_rows,
            batch_ms=self.batch_ms,
            spool_items=self.spool_rows,
            on_drop=self._dropped,
            name="history-writer",
        )
        self._stop_checks.clear()
        self._checker = threading.Thread(target=self._check_loop, name="history-health", daemon=True)
        self._checker.start()

    def close(self, timeout: float = CLOSE_TIMEOUT_S) -> list[Row]:
        """Commit what is pending and stop; the backend stays open (its owner closes it). Returns what was not stored.

        What could not be stored is said in the log with numbers: the rows of objects are left to their agents'
        rings (the next start asks them from the last stored number, as long as they still hold them); context
        and floor events are lost.
        """
        self._stop_checks.set()
        checker, self._checker = self._checker, None
        if checker is not None:
            checker.join(30.0)
        writer, self._writer = self._writer, None
        if writer is None:
            return []
        unwritten = writer.close(timeout)
        if unwritten:
            self._report_unwritten(unwritten, writer.last_error)
        return unwritten

    # ---------------------------------------------------------------- rows in

    def submit(self, rows: Sequence[Row], *, write_full: bool = False) -> None:
        """Queue ``rows``; ``write_full``: commit a full batch on the calling thread (the ingest's fast path)."""
        self._open_writer().submit_many(rows, write_full=write_full)

    @property
    def pending(self) -> int:
        """Rows submitted and not stored yet (the spool and the batch being written)."""
        return 0 if self._writer is None else self._writer.pending

    @property
    def writable(self) -> bool:
        """False while the database refuses writes (the rows wait in the spool)."""
        return self._writer is None or not self._writer.failing

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until every row submitted so far is committed (or dropped from a full spool); False on timeout."""
        return self._writer is None or self._writer.flush(timeout)

    def _open_writer(self) -> BatchWriter[Row]:
        if self._writer is None:
            raise AgentError("the history store is not open")
        return self._writer

    def _write(self, rows: list[Row]) -> None:
        try:
            result = self.backend.write(rows)
        except StorageError as exc:
            cause = exc.__cause__ or exc
            code = getattr(cause, "sqlite_errorname", None)
            what = f"{cause} ({code})" if code else str(cause)
            self.health.report_problem("writes", f"the database cannot take writes: {what}")
            raise
        self.inserted += result.inserted
        self.duplicates += result.duplicates
        self.quarantined += result.quarantined
        if not self.health.ok and self.health.resolve("writes", "writes work again; the spool was written"):
            log.warning("history store: the database takes writes again")
            if self._on_writable is not None:
                self._on_writable()

    def _dropped(self, rows: list[Row]) -> None:
        """Rows a full spool could not keep: objects' numbers are missing again, events are lost."""
        by_object: dict[str, list[int]] = {}
        events = 0
        for row in rows:
            object_id = _object_of(row)
            if object_id is None:
                events += 1
            else:
                by_object.setdefault(object_id, []).append(row.seq)
        self.dropped_object_rows += len(rows) - events
        self.lost_events += events
        if self._on_dropped is not None:
            for object_id, seqs in by_object.items():
                self._on_dropped(object_id, seqs)
        self._dropped_since_report += len(rows)
        now = time.monotonic()
        if now - self._reported_drop_at >= DROP_REPORT_EVERY_S:
            self._reported_drop_at = now
            log.error(
                "history store: the spool is full (%d rows) while the database cannot take writes: %d more rows"
                " dropped; so far %d rows of objects (asked of their agents' rings when the database takes writes"
                " again: lost only if the rings no longer hold them) and %d context and floor events (lost)",
                self.spool_rows,
                self._dropped_since_report,
                self.dropped_object_rows,
                self.lost_events,
            )
            self._dropped_since_report = 0

    def _report_unwritten(self, rows: list[Row], error: BaseException | None) -> None:
        objects = Counter(object_id for object_id in map(_object_of, rows) if object_id is not None)
        events = len(rows) - sum(objects.values())
        self.lost_events += events
        log.error(
            "history store: closing with %d rows not stored (%s): %d rows of %d objects (%s) are left to their"
            " agents' rings, which the next start asks from the last stored number while they still hold them;"
            " %d context and floor events are lost",
            len(rows),
            error or "the database did not take them in time",
            sum(objects.values()),
            len(objects),
            ", ".join(f"{o}: {n}" for o, n in objects.most_common(10)) + (" …" if len(objects) > 10 else ""),
            events,
        )

    # ---------------------------------------------------------------- health

    def _check_loop(self) -> None:
        while not self._stop_checks.wait(self.health_check_s):
            try:
                self.check_health()
            except Exception:
                log.exception("history store: the health check failed")

    def check_health(self) -> None:
        """Ask the backend what is wrong with its database; open a deleted or replaced one again."""
        problem = self.backend.problem()
        if problem is None:
            if self.health.resolve("database", "fine again"):
                log.warning("history store: %s is fine again", self.backend.redacted_url)
            return
        if problem.kind not in FRESH_KINDS:
            text = f"{problem.text} (writes go on through the open file; a restart could not open it for writing)"
            if self.health.report_problem("database", text):
                log.error("history store: %s", text)
            return
        if self.health.report_problem("database", problem.text):
            log.error("history store: %s; opening it again", problem.text)
        try:
            reopened = self.backend.reopen()
        except BackendError as exc:
            self.health.report_problem("database", f"{problem.text}; opening it again failed: {exc}")
            log.error(
                "history store: %s; opening it again failed (tried again in %g s): %s",
                problem.text,
                self.health_check_s,
                exc,
            )
            return
        self.reopened += 1
        if reopened.fresh:
            left = reopened.left_behind
            held = (
                f"the {left.get('poses', 0)} poses and {left.get('events', 0)} events it held are gone with it"
                if left
                else "what it held could not be counted and is gone with it"
            )
            action = (
                f"{held}; a new database is open at {self.backend.redacted_url}, and what the object agents'"
                " rings still hold is put back"
            )
            log.error("history store: %s: %s", problem.text, action)
            self.health.resolve("database", action)
            if self._on_fresh is not None:
                self._on_fresh()
        else:
            self.health.resolve("database", "connected again")
            log.warning("history store: %s: connected again", problem.text)

    # ---------------------------------------------------------------- what the stats show

    def spool(self) -> dict[str, Any]:
        """The spool's part of ``history/stats``: rows waiting, its bound, what it dropped, the oldest waiting."""
        writer = self._writer
        oldest: dict[str, Any] | None = None
        waiting = 0
        if writer is not None:
            waiting = writer.pending
            row = writer.oldest()
            if row is not None:
                oldest = _describe(row)
        return {
            "rows": waiting,
            "limit": self.spool_rows,
            "dropped": self.dropped_object_rows + self.lost_events,
            "oldest": oldest,
        }


def _describe(row: Row) -> dict[str, Any]:
    if type(row) is PoseRow:
        object_id, seq, t_obs, t_arr = row[0], row[1], row[2], row[3]
        stream = "object"
    else:
        stream, object_id, seq, t_obs, t_arr = row.stream, row.object, row.seq, row.t_obs, row.t_arr  # type: ignore[union-attr]
    return {
        "stream": stream,
        "object": object_id,
        "seq": seq,
        "time": t_obs,
        "waiting_s": round(max(0.0, time.time() - t_arr), 3),
    }
