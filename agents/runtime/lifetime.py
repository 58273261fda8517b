"""Signals and stop events: how a process of agents learns that it should stop."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


@contextmanager
def stop_on_signals(stop: threading.Event) -> Iterator[threading.Event]:
    """Within the block, SIGINT and SIGTERM set ``stop``; the previous handlers come back afterwards.

    Signals can only be caught in the main thread; elsewhere this installs nothing.
    """
    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():

        def _handler(_signum: int, _frame: Any) -> None:
            # The handler runs in the main thread, which may hold ``stop``'s own lock at this
            # instant (inside Event.wait): setting it here could deadlock, so another thread does.
            threading.Thread(target=stop.set, name="stop-signal", daemon=True).start()

        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, _handler)
    try:
        yield stop
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


def run_until_signal(stop: threading.Event, *, poll_s: float = 0.2) -> None:
    """Block until ``stop`` is set; SIGINT and SIGTERM set it."""
    with stop_on_signals(stop):
        while not stop.wait(poll_s):
            continue
