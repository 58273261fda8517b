"""Collects items on a thread of its own and hands them to a sink in batches (one transaction per batch).

While the sink fails (a full disk, a database that cannot be written) the items wait in a spool that
is bounded by ``spool_items``: what does not fit is dropped and handed to ``on_drop``, so its owner can
say what was lost (and fetch it again where it can). :attr:`BatchWriter.pending` counts every item not
written yet, the batch being written included; :meth:`BatchWriter.close` returns what it could not write.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import Generic, TypeVar

log = logging.getLogger(__name__)
T = TypeVar("T")

REMIND_EVERY_S = 30.0
"""While the sink keeps failing, how often the writer says so again."""


class BatchWriter(Generic[T]):
    """Collects items on a thread of its own and hands them to ``sink`` in batches.

    A batch is flushed when it holds ``batch_rows`` items or when its oldest
    item has waited ``batch_ms``; ``sink`` commits it (one transaction per
    batch) and raises when it cannot. A failed batch goes back to the front
    of the spool and is retried (the first ``batch_rows`` items as a probe,
    backing off to ``retry_max_s``); while the sink fails, the spool holds at
    most ``spool_items`` items (``None``: no bound) and the newest beyond are
    dropped, counted in :attr:`dropped` and handed to ``on_drop``. A sink
    that raises for one bad item would keep failing: such items are the
    sink's to set aside (the history backends quarantine them).

    ``submit_many(items, write_full=True)`` commits a full batch on the calling
    thread instead, which spares a busy producer the hand-off to the writer
    thread (the two never run ``sink`` at the same time); while the sink fails
    it only spools.
    """

    def __init__(
        self,
        sink: Callable[[list[T]], object],
        *,
        batch_rows: int = 2000,
        batch_ms: float = 50.0,
        spool_items: int | None = None,
        on_drop: Callable[[list[T]], None] | None = None,
        retry_max_s: float = 1.0,
        name: str = "batch",
    ) -> None:
        if batch_rows < 1 or batch_ms <= 0:
            raise ValueError(f"batch_rows must be >= 1 and batch_ms > 0, got {batch_rows} and {batch_ms}")
        if spool_items is not None and spool_items < 0:
            raise ValueError(f"spool_items must be >= 0 or None, got {spool_items}")
        self._sink = sink
        self.batch_rows = batch_rows
        self.batch_s = batch_ms / 1000.0
        self.spool_items = spool_items
        self._on_drop = on_drop
        self.retry_max_s = retry_max_s
        self.name = name
        self._pending: list[T] = []
        self._writing: list[list[T]] = []
        self._first_at = 0.0
        self._cond = threading.Condition()
        self._sink_lock = threading.Lock()
        self._closed = False
        self._close_by = 0.0
        self._retry_at = 0.0
        self._failed_in_a_row = 0
        self._reminded_at = 0.0
        self.submitted = 0
        self.written = 0
        self.batches = 0
        self.failures = 0
        self.dropped = 0
        self.last_error: BaseException | None = None
        """What the sink raised last, while it is failing (``None`` once a batch went through again)."""
        self.failing_since: float | None = None
        """Unix time of the first failure in the current run of failures, ``None`` while the sink works."""
        self.unwritten: list[T] = []
        """What :meth:`close` could not write."""
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    # ---------------------------------------------------------------- state

    @property
    def pending(self) -> int:
        """Items submitted and not written yet: the spool and the batches being written."""
        with self._cond:
            return len(self._pending) + sum(map(len, self._writing))

    @property
    def failing(self) -> bool:
        return self.failing_since is not None

    def oldest(self) -> T | None:
        """The oldest item not written yet (``None`` when none waits)."""
        with self._cond:
            if self._writing:
                return self._writing[0][0]
            return self._pending[0] if self._pending else None

    # ---------------------------------------------------------------- input

    def submit(self, item: T) -> None:
        self.submit_many([item])

    def submit_many(self, items: Sequence[T], *, write_full: bool = False) -> None:
        if not items:
            return
        dropped: list[T] = []
        with self._cond:
            first = not self._pending
            if first:
                self._first_at = time.monotonic()
            self._pending.extend(items)
            self.submitted += len(items)
            if self.failing:
                dropped = self._trim()
                batch = None
                if dropped:
                    self._cond.notify_all()  # a flush waits for written + dropped
            elif write_full and len(self._pending) >= self.batch_rows:
                batch, self._pending = self._pending, []
                self._writing.append(batch)
            else:
                batch = None
                if first or len(self._pending) >= self.batch_rows:
                    self._cond.notify()
        self._dropped(dropped)
        if batch is not None:
            self._write(batch)

    def _trim(self) -> list[T]:
        """Drop the newest items beyond the spool's bound (the caller holds the lock and calls :meth:`_dropped`)."""
        if self.spool_items is None:
            return []
        held = len(self._pending) + sum(map(len, self._writing))
        excess = min(held - self.spool_items, len(self._pending))
        if excess <= 0:
            return []
        dropped = self._pending[-excess:]
        del self._pending[-excess:]
        self.dropped += excess
        return dropped

    def _dropped(self, items: list[T]) -> None:
        if not items:
            return
        if self._on_drop is not None:
            try:
                self._on_drop(items)
            except Exception:
                log.exception("%s: handling %d dropped items failed", self.name, len(items))
        else:
            log.error(
                "%s: the spool is full (%d items) while the sink fails: dropped %d items (%d so far)",
                self.name,
                self.spool_items,
                len(items),
                self.dropped,
            )

    # ---------------------------------------------------------------- writing

    def _write(self, batch: list[T]) -> bool:
        """Hand ``batch`` (registered in ``_writing``) to the sink; on failure it goes back to the spool's front."""
        error: Exception | None = None
        with self._sink_lock:
            try:
                self._sink(batch)
            except Exception as exc:
                error = exc
            else:
                self._succeeded(batch)
        if error is not None:
            self._failed(batch, error)  # outside the sink's lock: it may call on_drop
            return False
        return True

    def _succeeded(self, batch: list[T]) -> None:
        with self._cond:
            self._writing.remove(batch)
            self.written += len(batch)
            self.batches += 1
            failing_since, self.failing_since = self.failing_since, None
            self.last_error = None
            self._failed_in_a_row = 0
            self._cond.notify_all()
        if failing_since is not None:
            log.warning("%s: writing again after %.1f s of failures", self.name, max(0.0, time.time() - failing_since))

    def _failed(self, batch: list[T], error: Exception) -> None:
        with self._cond:
            self._writing.remove(batch)
            self.failures += 1
            self._failed_in_a_row += 1
            self._pending[:0] = batch
            self._first_at = time.monotonic()
            first_failure = self.failing_since is None
            if first_failure:
                self.failing_since = time.time()
            self.last_error = error
            self._retry_at = time.monotonic() + min(self.retry_max_s, 0.05 * 2 ** (self._failed_in_a_row - 1))
            dropped = self._trim()
            held = len(self._pending) + sum(map(len, self._writing))
            self._cond.notify_all()
        now = time.monotonic()
        if first_failure or now - self._reminded_at >= REMIND_EVERY_S:
            self._reminded_at = now
            bound = "no bound" if self.spool_items is None else f"at most {self.spool_items}"
            log.error(
                "%s: writing %d items failed (%s: %s); %d wait in the spool (%s) and are tried again",
                self.name,
                len(batch),
                type(error).__name__,
                error,
                held,
                bound,
            )
        self._dropped(dropped)

    def _take(self) -> list[T] | None:
        with self._cond:
            while True:
                now = time.monotonic()
                if self._closed and now >= self._close_by:
                    return None
                if self._pending:
                    if self.failing:
                        wait = self._retry_at - now
                        if self._closed:
                            wait = min(wait, self._close_by - now)
                        if wait <= 0:
                            batch = self._pending[: self.batch_rows]
                            del self._pending[: self.batch_rows]
                            self._writing.append(batch)
                            return batch
                    else:
                        wait = self._first_at + self.batch_s - now
                        if len(self._pending) >= self.batch_rows or wait <= 0 or self._closed:
                            batch, self._pending = self._pending, []
                            self._writing.append(batch)
                            return batch
                    self._cond.wait(wait)
                elif self._closed:
                    return None
                else:
                    self._cond.wait()

    def _run(self) -> None:
        while True:
            batch = self._take()
            if batch is None:
                return
            self._write(batch)

    # ---------------------------------------------------------------- end

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until every item submitted so far is written or dropped; False on timeout (the sink still fails)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            target = self.submitted
            self._first_at = 0.0
            self._cond.notify_all()
            while self.written + self.dropped < target:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def close(self, timeout: float = 10.0) -> list[T]:
        """Write what is pending, trying a failing sink again until ``timeout``; returns what could not be written.

        Items it could not write are said with their number in the log (never dropped in silence) and kept in
        :attr:`unwritten` for the owner, who may know where they can be fetched again.
        """
        with self._cond:
            self._closed = True
            self._close_by = time.monotonic() + timeout
            self._cond.notify_all()
        self._thread.join(timeout + 1.0)
        with self._cond:
            unwritten = [item for batch in self._writing for item in batch] + self._pending
            self._pending = []
        self.unwritten = unwritten
        if unwritten:
            log.error(
                "%s: %d items could not be written before close (%d written, %d dropped while the spool was full;"
                " the sink's last error: %s)",
                self.name,
                len(unwritten),
                self.written,
                self.dropped,
                self.last_error,
            )
        return unwritten
