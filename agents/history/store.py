"""The store: rows go to the backend in batches, one transaction each, counted as new or already stored."""

from __future__ import annotations

from collections.abc import Sequence

from roomsense.agents.runtime import AgentError, BatchWriter

from .backends import HistoryBackend
from .records import Row


class HistoryStore:
    """A :class:`~roomsense.agents.runtime.BatchWriter` in front of a backend, open while its agent runs."""

    def __init__(self, backend: HistoryBackend, *, batch_rows: int, batch_ms: float) -> None:
        self.backend = backend
        self.batch_rows = batch_rows
        self.batch_ms = batch_ms
        self.inserted = 0
        """Rows the backend stored."""
        self.duplicates = 0
        """Rows it already held (a replay or a backfill of what came live)."""
        self._writer: BatchWriter[Row] | None = None

    def open(self) -> None:
        if self._writer is not None:
            raise AgentError("the history store is already open")
        self._writer = BatchWriter(
            self._write, batch_rows=self.batch_rows, batch_ms=self.batch_ms, name="history-writer"
        )

    def submit(self, rows: Sequence[Row], *, write_full: bool = False) -> None:
        """Queue ``rows``; ``write_full``: commit a full batch on the calling thread (the ingest's fast path)."""
        self._open_writer().submit_many(rows, write_full=write_full)

    @property
    def pending(self) -> int:
        return 0 if self._writer is None else self._writer.pending

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until every row submitted so far is committed; False on timeout."""
        return self._writer is None or self._writer.flush(timeout)

    def close(self) -> None:
        """Commit what is pending and stop the writer; the backend stays open (its owner closes it)."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.close()

    def _open_writer(self) -> BatchWriter[Row]:
        if self._writer is None:
            raise AgentError("the history store is not open")
        return self._writer

    def _write(self, rows: list[Row]) -> None:
        new = self.backend.write(rows)
        self.inserted += new
        self.duplicates += len(rows) - new
