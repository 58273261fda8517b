"""The one callback-to-thread worker: items in order, per item or in batches, ticks, drops, pulled channels."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from roomsense.agents.runtime import Item, SampleWorker, open_session

from ...support.waiting import eventually


def test_per_item_handler_survives_an_item_that_fails() -> None:
    handled: list[int] = []

    def handler(item: int) -> None:
        if item == 3:
            raise ValueError("bad item")
        handled.append(item)

    with SampleWorker(handler, max_pending=100) as worker:
        for item in range(6):
            worker.push(item)
        assert worker.drain()
    assert handled == [0, 1, 2, 4, 5]
    assert worker.errors == 1
    assert (worker.received, worker.handled) == (6, 6)


def test_batch_handler_gets_whole_batches_in_order() -> None:
    gate = threading.Event()
    batches: list[list[int]] = []

    def handle(items: list[int]) -> None:
        gate.wait(5)
        batches.append(items)

    with SampleWorker(batch_handler=handle, batch=4) as worker:
        worker.push(-1)  # the worker takes this one alone and waits at the gate
        assert eventually(lambda: worker.pending == 0, timeout=5)
        for item in range(10):
            worker.push(item)
        gate.set()
        assert worker.drain()
    assert batches == [[-1], [0, 1, 2, 3], [4, 5, 6, 7], [8, 9]]


def test_full_queue_drops_and_counts_instead_of_blocking_the_caller() -> None:
    gate = threading.Event()
    worker = SampleWorker(lambda _item: gate.wait(5), max_pending=2)
    started = time.monotonic()
    for item in range(10):
        worker.push(item)
    assert time.monotonic() - started < 1.0
    # At most one batch (up to max_pending items) is with the blocked handler and max_pending wait in the queue.
    assert worker.dropped >= 10 - 2 * 2
    gate.set()
    assert worker.drain()
    worker.close()
    assert worker.handled + worker.dropped == 10


def test_tick_runs_on_the_worker_thread_while_idle() -> None:
    ticks: list[str] = []
    worker = SampleWorker(batch_handler=lambda _items: None, tick=lambda: ticks.append(threading.current_thread().name))
    worker.tick_s = 0.01
    try:
        assert eventually(lambda: len(ticks) >= 3, timeout=5)
    finally:
        worker.close()
    assert set(ticks) == {worker.name}


def test_close_handles_what_was_queued_and_refuses_what_comes_after() -> None:
    handled: list[int] = []
    worker = SampleWorker(handled.append)
    for item in range(100):
        worker.push(item)
    worker.close()
    worker.push(100)
    assert handled == list(range(100))


def test_exactly_one_handler_kind() -> None:
    with pytest.raises(ValueError, match="exactly one"):
        SampleWorker()
    with pytest.raises(ValueError, match="exactly one"):
        SampleWorker(print, batch_handler=print)
    with SampleWorker(print) as worker, pytest.raises(ValueError, match="batch_handler"):
        worker.pull(None)  # type: ignore[arg-type]


def test_on_sample_copies_samples_and_pull_empties_a_fifo_channel(zenoh_endpoint: str) -> None:
    """Samples through a callback arrive as Items; samples through a pulled FIFO channel too, none lost."""
    items: list[Item] = []
    lock = threading.Lock()

    def keep(batch: list[Item]) -> None:
        with lock:
            items.extend(batch)

    with open_session(connect=[zenoh_endpoint]) as listening, open_session(connect=[zenoh_endpoint]) as putting:
        worker = SampleWorker(batch_handler=keep)
        callback = listening.declare_subscriber("lab/r/cb/*", worker.on_sample)
        pulled = listening.declare_subscriber("lab/r/pulled/*", zenoh.handlers.FifoChannel(10_000))
        worker.pull(pulled)
        time.sleep(0.3)
        for n in range(500):
            putting.put(f"lab/r/pulled/{n % 5}", f"{n}".encode(), encoding="application/json")
        putting.put("lab/r/cb/x", b"{}", encoding="application/json;roomsense/pose", timestamp=putting.new_timestamp())
        assert eventually(lambda: len(items) == 501, timeout=10)
        worker.close()
        callback.undeclare()
        pulled.undeclare()
    by_key = [item for item in items if item.key == "lab/r/cb/x"]
    assert len(by_key) == 1 and by_key[0].payload == b"{}"
    assert by_key[0].encoding == "application/json;roomsense/pose"
    assert by_key[0].arrival > 0
    assert by_key[0].hlc.endswith(f"/{putting.zid()}")  # the timestamp names its publisher
    pulled_numbers = sorted(int(item.payload) for item in items if item.key.startswith("lab/r/pulled/"))
    assert pulled_numbers == list(range(500))
    assert worker.received == worker.handled == 501
