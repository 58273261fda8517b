"""Collects items on a thread of its own and hands them to a sink in batches (one transaction per batch)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import Generic, TypeVar

log = logging.getLogger(__name__)
T = TypeVar("T")


class BatchWriter(Generic[T]):
    """Collects items on a thread of its own and hands them to ``sink`` in batches.

    A batch is flushed when it holds ``batch_rows`` items or when its oldest
    item has waited ``batch_ms``; ``sink`` commits it (one transaction per
    batch). A failing sink is logged and counted, its batch is kept and
    retried on the next flush, so nothing accepted is dropped silently.
    ``submit_many(items, write_full=True)`` commits a full batch on the calling
    thread instead, which spares a busy producer the hand-off to the writer
    thread (the two never run ``sink`` at the same time).
    """

    def __init__(
        self, sink: Callable[[list[T]], object], *, batch_rows: int = 2000, batch_ms: float = 50.0, name: str = "batch"
    ) -> None:
        if batch_rows < 1 or batch_ms <= 0:
            raise ValueError(f"batch_rows must be >= 1 and batch_ms > 0, got {batch_rows} and {batch_ms}")
        self._sink = sink
        self.batch_rows = batch_rows
        self.batch_s = batch_ms / 1000.0
        self._pending: list[T] = []
        self._first_at = 0.0
        self._cond = threading.Condition()
        self._sink_lock = threading.Lock()
        self._closed = False
        self.submitted = 0
        self.written = 0
        self.batches = 0
        self.failures = 0
        self.name = name
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, item: T) -> None:
        with self._cond:
            first = not self._pending
            if first:
                self._first_at = time.monotonic()
            self._pending.append(item)
            self.submitted += 1
            if first or len(self._pending) >= self.batch_rows:
                self._cond.notify()

    def submit_many(self, items: Sequence[T], *, write_full: bool = False) -> None:
        if not items:
            return
        with self._cond:
            first = not self._pending
            if first:
                self._first_at = time.monotonic()
            self._pending.extend(items)
            self.submitted += len(items)
            if write_full and len(self._pending) >= self.batch_rows:
                batch, self._pending = self._pending, []
            else:
                if first or len(self._pending) >= self.batch_rows:
                    self._cond.notify()
                return
        try:
            self._write(batch)
        except Exception:
            log.exception("%s: writing %d rows failed; kept for the next try", self.name, len(batch))
            with self._cond:
                self._pending[:0] = batch
                self._first_at = time.monotonic()
                self._cond.notify()

    def _write(self, batch: list[T]) -> None:
        with self._sink_lock:
            try:
                self._sink(batch)
            except Exception:
                self.failures += 1
                raise
            with self._cond:
                self.written += len(batch)
                self.batches += 1

    @property
    def pending(self) -> int:
        return len(self._pending)

    def _take(self) -> list[T] | None:
        with self._cond:
            while True:
                if self._pending:
                    wait = self._first_at + self.batch_s - time.monotonic()
                    if len(self._pending) >= self.batch_rows or wait <= 0 or self._closed:
                        batch, self._pending = self._pending, []
                        return batch
                    self._cond.wait(wait)
                elif self._closed:
                    return None
                else:
                    self._cond.wait()

    def _run(self) -> None:
        retry: list[T] = []
        failed_in_a_row = 0
        while True:
            if retry:
                with self._cond:
                    extra, self._pending = self._pending, []
                batch = retry + extra
            else:
                taken = self._take()
                if taken is None:
                    return
                batch = taken
            try:
                self._write(batch)
            except Exception:
                failed_in_a_row += 1
                retry = batch
                if self._closed and failed_in_a_row >= 3:
                    log.error("%s: giving up on %d rows after %d failures at close", self.name, len(batch), 3)
                    return
                log.exception("%s: writing %d rows failed; kept for the next try", self.name, len(batch))
                time.sleep(min(1.0, 0.01 * 2**failed_in_a_row))
                continue
            retry = []
            failed_in_a_row = 0

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until every item submitted so far has been handed to the sink; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            target = self.submitted
            self._first_at = 0.0
            self._cond.notify()
        while time.monotonic() < deadline:
            if self.written >= target:
                return True
            time.sleep(0.002)
        return self.written >= target

    def close(self, timeout: float = 10.0) -> None:
        """Flush what is pending and stop the thread."""
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout)
