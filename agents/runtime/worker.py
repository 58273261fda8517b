"""Moves work off Zenoh's receive path: callbacks only append, one thread of the agent does the work.

A slow Python callback blocks the whole session's receive path, so every
callback of an agent goes through a :class:`SampleWorker`: the callback appends
to a deque (no lock, no decoding) and the worker's thread takes up to ``batch``
items at a time and hands them on, so a burst costs one wake-up.

* ``SampleWorker(handle)`` calls ``handle(item)`` for each item; an exception is
  logged and counted, the next item goes on.
* ``SampleWorker(batch_handler=handle_many)`` calls ``handle_many(items)`` once per
  batch, for ingest paths where per-item calls cost too much.

Items are whatever is pushed: a ``zenoh.Query``, a ``zenoh.Sample``, or an
:class:`Item` copy of a sample (:meth:`SampleWorker.on_sample` makes one: key,
payload bytes, encoding and arrival time, so the Zenoh sample is released at
once). When more than ``max_pending`` items wait, new ones are dropped and
counted: the callback never blocks Zenoh. ``tick`` runs on the worker every
``tick_s``, for work that is coalesced in time.

A high-rate stream can skip the callback altogether: :meth:`SampleWorker.pull`
takes a subscriber declared with a FIFO channel and empties it on a thread of
its own, which calls the batch handler itself. Zenoh then queues samples without
entering Python per sample; a full channel holds Zenoh back (flow control)
instead of dropping.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, NamedTuple

import zenoh

log = logging.getLogger(__name__)

_FIRST_IDLE_S = 0.0005
_new_item = tuple.__new__
"""Makes an :class:`Item` without the NamedTuple's own ``__new__``, a Python function too slow per sample."""


class Item(NamedTuple):
    """A sample copied out of Zenoh's callback."""

    key: str
    payload: bytes
    encoding: str
    arrival: float
    hlc: str = ""
    """The sample's timestamp as text (``<ntp64>/<zenoh id>``: its HLC time and its publisher), ``""`` without one."""


def _hlc(sample: zenoh.Sample) -> str:
    timestamp = sample.timestamp
    return "" if timestamp is None else str(timestamp)


class SampleWorker:
    """One thread that handles what Zenoh callbacks push, in order, in batches."""

    def __init__(
        self,
        handler: Callable[[Any], None] | None = None,
        *,
        batch_handler: Callable[[list[Any]], None] | None = None,
        tick: Callable[[], None] | None = None,
        tick_s: float = 0.05,
        batch: int = 4096,
        max_pending: int = 10_000,
        name: str = "worker",
    ) -> None:
        if (handler is None) == (batch_handler is None):
            raise ValueError("give a SampleWorker exactly one of handler and batch_handler")
        self._handler = handler
        self._batch_handler = batch_handler
        self._tick = tick
        self.tick_s = tick_s
        self.batch = batch
        self.max_pending = max_pending
        self.name = name
        self._queue: deque[Any] = deque()
        self._wake = threading.Event()
        self._sleeping = False
        self._closed = False
        self._received = 0
        self._handled = 0
        self.dropped = 0
        self.errors = 0
        self._pullers: list[_Puller] = []
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    # ---------------------------------------------------------------- counters

    @property
    def received(self) -> int:
        return self._received + sum(puller.received for puller in self._pullers)

    @property
    def handled(self) -> int:
        return self._handled + sum(puller.handled for puller in self._pullers)

    @property
    def pending(self) -> int:
        return len(self._queue)

    # ---------------------------------------------------------------- input

    def push(self, item: Any) -> None:
        """Queue one item (from a callback or any thread); never blocks."""
        if self._closed:
            return
        queue = self._queue
        if len(queue) >= self.max_pending:
            self._drop()
            return
        self._received += 1
        queue.append(item)
        if self._sleeping:
            self._wake.set()

    __call__ = push

    def _drop(self) -> None:
        self.dropped += 1
        if self.dropped == 1 or self.dropped % 10_000 == 0:
            log.warning("%s: %d items dropped (the worker is behind)", self.name, self.dropped)

    def on_sample(self, sample: zenoh.Sample) -> None:
        """A subscriber callback: queue the sample as an :class:`Item` (:meth:`push`, inlined: it runs per sample)."""
        if self._closed:
            return
        queue = self._queue
        if len(queue) >= self.max_pending:
            self._drop()
            return
        self._received += 1
        fields = (str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding), time.time(), _hlc(sample))
        queue.append(_new_item(Item, fields))
        if self._sleeping:
            self._wake.set()

    def pull(self, subscriber: zenoh.Subscriber, *, idle_s: float = 0.01) -> None:
        """Empty ``subscriber`` (declared with a FIFO channel) on a thread of its own, in batches of :class:`Item`.

        The thread looks into an empty channel again after 0.5 ms, backing off
        to ``idle_s`` while it stays empty. It calls the batch handler itself,
        so that handler must be safe to call from two threads. :meth:`close`
        empties the channel once more and stops the thread; undeclare the
        subscriber after it.
        """
        if self._batch_handler is None:
            raise ValueError(f"{self.name}: pull() needs a worker made with batch_handler")
        puller = _Puller(self, subscriber, idle_s)
        self._pullers.append(puller)
        puller.start()

    # ---------------------------------------------------------------- the thread

    def _run(self) -> None:
        queue = self._queue
        next_tick = time.monotonic() + self.tick_s
        while not self._closed or queue:
            if queue:
                items: list[Any] = []
                popleft = queue.popleft
                with contextlib.suppress(IndexError):
                    for _ in range(min(len(queue), self.batch)):
                        items.append(popleft())
                self.handle(items)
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

    def handle(self, items: list[Any]) -> None:
        """Hand ``items`` to the handler; an exception is logged and counted, never raised."""
        if self._batch_handler is not None:
            try:
                self._batch_handler(items)
            except Exception:
                self.errors += 1
                log.exception("%s: handling %d items failed", self.name, len(items))
            return
        handler = self._handler
        assert handler is not None
        for item in items:
            try:
                handler(item)
            except Exception:
                self.errors += 1
                log.exception("%s: handler failed", self.name)

    # ---------------------------------------------------------------- end

    def drain(self, timeout: float = 10.0) -> bool:
        """Wait until everything received so far has been handled or dropped; False on timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.handled >= self.received:
                return True
            time.sleep(0.002)
        return self.handled >= self.received

    def close(self, timeout: float = 10.0) -> None:
        """Stop taking items, handle the queued ones (and what the pulled channels still hold), join."""
        self._closed = True
        self._wake.set()
        for puller in self._pullers:
            puller.stop(timeout)
        self._thread.join(timeout)

    def __enter__(self) -> SampleWorker:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


class _Puller(threading.Thread):
    """Takes samples out of one subscriber's channel and hands them to the worker's batch handler."""

    def __init__(self, worker: SampleWorker, subscriber: zenoh.Subscriber, idle_s: float) -> None:
        super().__init__(name=f"{worker.name}-pull", daemon=True)
        self._worker = worker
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
        batch = self._worker.batch
        handle = self._worker.handle
        clock = time.time
        new_item = _new_item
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
                    stamp = sample.timestamp
                    hlc = "" if stamp is None else str(stamp)
                    fields = (str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding), clock(), hlc)
                    append(new_item(Item, fields))
            except zenoh.ZError:
                stopping = True  # the subscriber was undeclared
            except Exception:
                self._worker.errors += 1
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
