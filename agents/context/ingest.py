"""Moves samples off Zenoh's receive path in batches: the callback only appends, one worker thread handles.

The callback copies the key, payload bytes, encoding and arrival time into a
deque (no locks, no decoding); the worker drains up to ``batch`` items at a
time and hands them to the handler, so per-sample overhead stays a few
microseconds and a burst costs one wake-up. When more than ``max_pending``
items wait, new ones are dropped and counted (the callback never blocks
Zenoh). ``tick`` runs on the worker every ``tick_s`` and after each batch
that arrives when it is due, for work that is coalesced in time.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import NamedTuple

import zenoh

log = logging.getLogger(__name__)


class Item(NamedTuple):
    key: str
    payload: bytes
    encoding: str
    arrival: float


class BatchIngest:
    def __init__(
        self,
        handler: Callable[[list[Item]], None],
        *,
        tick: Callable[[], None] | None = None,
        tick_s: float = 0.05,
        batch: int = 4096,
        max_pending: int = 500_000,
        name: str = "ingest",
    ) -> None:
        self._handler = handler
        self._tick = tick
        self.tick_s = tick_s
        self._batch = batch
        self._max_pending = max_pending
        self._queue: deque[Item] = deque()
        self._wake = threading.Event()
        self._sleeping = False
        self._stop = False
        self.name = name
        self.received = 0
        self.handled = 0
        self.dropped = 0
        self.errors = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def __call__(self, sample: zenoh.Sample) -> None:
        queue = self._queue
        if len(queue) >= self._max_pending:
            self.dropped += 1
            if self.dropped == 1 or self.dropped % 10_000 == 0:
                log.warning("%s: %d samples dropped (the worker is behind)", self.name, self.dropped)
            return
        self.received += 1
        queue.append(Item(str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding), time.time()))
        if self._sleeping:
            self._wake.set()

    def push(self, item: Item) -> None:
        """Queue an item made elsewhere (a reply, a replayed sample)."""
        self.received += 1
        self._queue.append(item)
        if self._sleeping:
            self._wake.set()

    def _run(self) -> None:
        queue = self._queue
        next_tick = time.monotonic() + self.tick_s
        while not self._stop or queue:
            if queue:
                items: list[Item] = []
                popleft = queue.popleft
                with contextlib.suppress(IndexError):  # another thread may drain concurrently
                    for _ in range(min(len(queue), self._batch)):
                        items.append(popleft())
                try:
                    self._handler(items)
                except Exception:
                    self.errors += 1
                    log.exception("%s: handling %d samples failed", self.name, len(items))
                self.handled += len(items)
            else:
                self._sleeping = True
                if not queue:
                    self._wake.wait(min(self.tick_s, 0.05))
                self._sleeping = False
                self._wake.clear()
            if self._tick is not None and time.monotonic() >= next_tick:
                next_tick = time.monotonic() + self.tick_s
                try:
                    self._tick()
                except Exception:
                    self.errors += 1
                    log.exception("%s: periodic work failed", self.name)

    @property
    def pending(self) -> int:
        return len(self._queue)

    def drain(self, timeout: float = 10.0) -> bool:
        """Wait until everything received so far has been handled; False on timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.handled >= self.received:
                return True
            time.sleep(0.002)
        return self.handled >= self.received

    def close(self, timeout: float = 10.0) -> None:
        self._stop = True
        self._wake.set()
        self._thread.join(timeout)
