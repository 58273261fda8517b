"""Moves samples off Zenoh's receive path in batches: the callback only appends, one worker thread handles.

The callback copies the key, payload bytes, encoding and arrival time into a
deque (no locks, no decoding); the worker drains up to ``batch`` items at a
time and hands them to the handler, so per-sample overhead stays a few
microseconds and a burst costs one wake-up. When more than ``max_pending``
items wait, new ones are dropped and counted (the callback never blocks
Zenoh). ``tick`` runs on the worker every ``tick_s`` and after each batch
that arrives when it is due, for work that is coalesced in time.

A high-rate stream can skip the callback altogether: :meth:`BatchIngest.pull`
takes a subscriber declared with a FIFO channel and empties it on a thread of
its own, which calls the handler itself. Zenoh then queues samples without
entering Python per sample, and no thread hands batches to another; a full
channel holds Zenoh back (flow control) instead of dropping.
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

_FIRST_IDLE_S = 0.0005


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
        self._received = 0
        self._handled = 0
        self.dropped = 0
        self.errors = 0
        self._pullers: list[_Puller] = []
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    @property
    def received(self) -> int:
        return self._received + sum(puller.received for puller in self._pullers)

    @property
    def handled(self) -> int:
        return self._handled + sum(puller.handled for puller in self._pullers)

    def pull(self, subscriber: zenoh.Subscriber, *, idle_s: float = 0.01) -> None:
        """Empty ``subscriber`` (declared with a FIFO channel) on a thread of its own, in batches.

        The thread looks into an empty channel again after 0.5 ms, backing off
        to ``idle_s`` while it stays empty. The handler is called from that
        thread too, so it must be safe to call from two threads. :meth:`close`
        empties the channel once more and stops the thread; undeclare the
        subscriber after it.
        """
        puller = _Puller(self, subscriber, idle_s)
        self._pullers.append(puller)
        puller.start()

    def __call__(self, sample: zenoh.Sample) -> None:
        queue = self._queue
        if len(queue) >= self._max_pending:
            self.dropped += 1
            if self.dropped == 1 or self.dropped % 10_000 == 0:
                log.warning("%s: %d samples dropped (the worker is behind)", self.name, self.dropped)
            return
        self._received += 1
        queue.append(Item(str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding), time.time()))
        if self._sleeping:
            self._wake.set()

    def push(self, item: Item) -> None:
        """Queue an item made elsewhere (a reply, a replayed sample)."""
        self._received += 1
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
                self._handle(items)
                self._handled += len(items)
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
        for puller in self._pullers:
            puller.stop(timeout)
        self._thread.join(timeout)

    def _handle(self, items: list[Item]) -> None:
        try:
            self._handler(items)
        except Exception:
            self.errors += 1
            log.exception("%s: handling %d samples failed", self.name, len(items))


class _Puller(threading.Thread):
    """Takes samples out of one subscriber's channel and hands them to the ingest's handler."""

    def __init__(self, ingest: BatchIngest, subscriber: zenoh.Subscriber, idle_s: float) -> None:
        super().__init__(name=f"{ingest.name}-pull", daemon=True)
        self._ingest = ingest
        self._subscriber = subscriber
        self._idle_s = idle_s
        self._stopping = False
        self.received = 0
        self.handled = 0

    def stop(self, timeout: float) -> None:
        self._stopping = True
        self.join(timeout)

    def run(self) -> None:
        try_recv = self._subscriber.try_recv
        batch = self._ingest._batch
        handle = self._ingest._handle
        clock = time.time
        new_item = tuple.__new__  # Item's own __new__ is a Python function: too slow per sample
        idle_s = _FIRST_IDLE_S
        while True:
            stopping = self._stopping
            items: list[Item] = []
            append = items.append
            try:
                while len(items) < batch:
                    sample = try_recv()
                    if sample is None:
                        break
                    fields = (str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding), clock())
                    append(new_item(Item, fields))
            except zenoh.ZError:
                stopping = True  # the subscriber was undeclared
            except Exception:
                self._ingest.errors += 1
                log.exception("%s: taking samples from the channel failed", self.name)
            if items:
                self.received += len(items)
                handle(items)
                self.handled += len(items)
                idle_s = _FIRST_IDLE_S
            elif stopping:
                return
            else:
                time.sleep(idle_s)
                idle_s = min(idle_s * 2, self._idle_s)
