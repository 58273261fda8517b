"""Polls an object's readers concurrently, one thread per reader.

Every scan cycle the agent triggers all working readers at once and waits at
most the cycle's budget: a slow reader is simply absent from that cycle (its
late answer is discarded), it never delays the others. A reader that raises
(or times out ``timeouts_down`` scans in a row) is marked down and reopened by its own thread with exponential backoff
between ``reopen_min_s`` and ``reopen_max_s``; the agent learns of both
transitions through :meth:`ReaderPool.cycle` so that ReaderDown / ReaderUp
events are published in order from the scan loop.

The pool owns its drivers and the :class:`~roomsense.agents.runtime.devices.DeviceScope` they
were opened in (what they share, e.g. one simulated object): :meth:`ReaderPool.close` closes both.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from roomsense.agents.runtime.devices import DeviceScope, ReaderTimeout
from roomsense.protocol.messages import TagRead

from .errors import ObjectAgentError

log = logging.getLogger(__name__)


class Reader(Protocol):
    """What the pool needs of a reader driver (a :class:`~roomsense.agents.runtime.devices.ReaderDriver`)."""

    def scan(self, timeout: float) -> TagRead | None: ...

    def close(self) -> None: ...

    def reopen(self) -> None: ...


@dataclass(frozen=True, slots=True)
class ReaderChange:
    """A reader went down (``up`` False, with ``reason``) or came back."""

    reader: str
    up: bool
    reason: str = ""


@dataclass(slots=True)
class CycleResult:
    reads: list[TagRead] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    changes: list[ReaderChange] = field(default_factory=list)
    readers_up: int = 0


class _Slot:
    """One reader and the thread that drives it."""

    def __init__(self, pool: ReaderPool, reader_id: str, driver: Reader, up: bool) -> None:
        self.pool = pool
        self.reader_id = reader_id
        self.driver = driver
        self.up = up
        self.timeouts = 0
        self.busy = False
        self.trigger = threading.Event()
        self.cycle = 0
        self.budget = 0.0
        self.reopens = 0
        self.thread = threading.Thread(target=self._run, name=f"reader-{reader_id}", daemon=True)

    def _run(self) -> None:
        pool = self.pool
        while not pool.stopping.is_set():
            if not self.up:
                self._reopen_with_backoff()
                continue
            if not self.trigger.wait(0.2):
                continue
            self.trigger.clear()
            cycle, budget = self.cycle, self.budget
            try:
                read = self.driver.scan(budget)
            except ReaderTimeout as exc:
                self.timeouts += 1
                if self.timeouts >= pool.timeouts_down:
                    self._mark_down(exc, f"no answer in {self.timeouts} scans")
                pool.answer(self, cycle, None)
                continue
            except Exception as exc:
                self._mark_down(exc)
                pool.answer(self, cycle, None)
                continue
            self.timeouts = 0
            pool.answer(self, cycle, read)

    def _mark_down(self, exc: BaseException, reason: str = "") -> None:
        self.up = False
        self.timeouts = 0
        reason = reason or f"{type(exc).__name__}: {exc}"
        log.warning("reader %s down: %s", self.reader_id, reason)
        self.pool.report(ReaderChange(self.reader_id, False, reason))

    def _reopen_with_backoff(self) -> None:
        """Reopen until it works; a reader that stays down is said again every ``pool.report_every_s`` (and when
        its reason changes), so a device that never comes is never silent."""
        pool = self.pool
        delay = pool.reopen_min_s
        since = time.monotonic()
        said_at, said_reason = since, ""
        tries = 0
        while not pool.stopping.is_set():
            if pool.stopping.wait(delay):
                return
            try:
                self.driver.reopen()
            except Exception as exc:
                self.reopens += 1
                tries += 1
                delay = min(delay * 2.0, pool.reopen_max_s)
                reason, now = f"{type(exc).__name__}: {exc}", time.monotonic()
                if (reason != said_reason and said_reason) or now - said_at >= pool.report_every_s:
                    log.warning(
                        "reader %s still cannot be opened after %d tries in %.0f s (%s); trying again every %.1f s",
                        self.reader_id,
                        tries,
                        now - since,
                        reason,
                        delay,
                    )
                    said_at = now
                else:
                    log.debug("reader %s reopen failed (%s); next try in %.2fs", self.reader_id, exc, delay)
                said_reason = reason
                continue
            self.up = True
            log.warning("reader %s back up", self.reader_id)
            pool.report(ReaderChange(self.reader_id, True))
            return


class ReaderPool:
    """The readers of one object, scanned together once per cycle."""

    def __init__(
        self,
        readers: Sequence[tuple[str, Reader]],
        *,
        reopen_min_s: float = 0.1,
        reopen_max_s: float = 5.0,
        timeouts_down: int = 3,
        report_every_s: float = 30.0,
        down: Mapping[str, str] | None = None,
        specs: Mapping[str, str] | None = None,
        scope: DeviceScope | None = None,
    ) -> None:
        """``down`` names readers that could not be opened (id → reason): they start down and are reopened.

        ``specs`` (id → spec) say where each reader was opened, for :meth:`describe`.
        """
        if not readers:
            raise ObjectAgentError("an object needs at least one reader")
        down = dict(down or {})
        self.specs = dict(specs or {})
        self.opened_down = down
        """The readers that could not be opened at the start (id → reason)."""
        self.scope = scope
        self.timeouts_down = timeouts_down
        self.report_every_s = report_every_s
        """How often a reader that stays down is said again while it is retried."""
        self.reopen_min_s = reopen_min_s
        self.reopen_max_s = max(reopen_max_s, reopen_min_s)
        self.stopping = threading.Event()
        self._lock = threading.Condition()
        self._cycle = 0
        self._answers: dict[str, TagRead | None] = {}
        self._waiting: set[str] = set()
        self._changes = [ReaderChange(reader_id, False, reason) for reader_id, reason in down.items()]
        self._slots = [_Slot(self, reader_id, driver, reader_id not in down) for reader_id, driver in readers]
        for slot in self._slots:
            slot.thread.start()

    @property
    def reader_ids(self) -> list[str]:
        return [slot.reader_id for slot in self._slots]

    @property
    def drivers(self) -> dict[str, Reader]:
        """Reader id → its driver."""
        return {slot.reader_id: slot.driver for slot in self._slots}

    def describe(self) -> str:
        """``R1 (rdm6300:///dev/ttyUSB0), R2 (sim://)``, and those that could not be opened yet, with why."""
        named = ", ".join(
            f"{reader_id} ({self.specs[reader_id]})" if reader_id in self.specs else reader_id
            for reader_id in self.reader_ids
        )
        if self.opened_down:
            named += "; not open yet: " + ", ".join(f"{rid} ({why})" for rid, why in self.opened_down.items())
        return named

    def report(self, change: ReaderChange) -> None:
        with self._lock:
            self._changes.append(change)
            self._lock.notify_all()

    def answer(self, slot: _Slot, cycle: int, read: TagRead | None) -> None:
        with self._lock:
            slot.busy = False
            if cycle != self._cycle:
                return
            self._answers[slot.reader_id] = read
            self._waiting.discard(slot.reader_id)
            self._lock.notify_all()

    def cycle(self, budget_s: float) -> CycleResult:
        """Trigger every working reader, wait up to ``budget_s`` for their answers, and collect them."""
        deadline = time.monotonic() + budget_s
        with self._lock:
            self._cycle += 1
            self._answers = {}
            self._waiting = set()
            for slot in self._slots:
                if slot.up and not slot.busy:
                    slot.busy = True
                    slot.cycle = self._cycle
                    slot.budget = budget_s
                    self._waiting.add(slot.reader_id)
                    slot.trigger.set()
            while self._waiting:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._lock.wait(remaining)
            answers = self._answers
            changes, self._changes = self._changes, []
            self._cycle += 1  # late answers of this cycle are discarded
        result = CycleResult(changes=changes)
        for slot in self._slots:
            read = answers.get(slot.reader_id)
            if read is not None:
                result.reads.append(read)
            if not slot.up:
                result.failed.append(slot.reader_id)
        result.readers_up = sum(1 for slot in self._slots if slot.up)
        return result

    def close(self) -> None:
        self.stopping.set()
        for slot in self._slots:
            slot.trigger.set()
        for slot in self._slots:
            slot.thread.join(2.0)
            try:
                slot.driver.close()
            except Exception as exc:
                log.debug("reader %s close: %s", slot.reader_id, exc)
        if self.scope is not None:
            self.scope.close()

    def __enter__(self) -> ReaderPool:
        return self

    def __exit__(self, *_exc: Any) -> None:
        self.close()
