"""SIGTERM/SIGINT stop an agent even when they land while the main thread holds the stop event's lock."""

from __future__ import annotations

import signal
import threading

from roomsense.agents.runtime import stop_on_signals


def test_a_signal_inside_event_wait_sets_stop_without_deadlock() -> None:
    stop = threading.Event()
    with stop_on_signals(stop):
        # Event.wait holds the event's condition lock for a moment; a handler that called
        # stop.set() right there would wait for that lock forever (seen as an agent that
        # ignores SIGTERM). Raise the signal exactly in that window.
        with stop._cond:
            signal.raise_signal(signal.SIGTERM)
            assert not stop.is_set()
        assert stop.wait(5.0)


def test_previous_handlers_come_back() -> None:
    before = signal.getsignal(signal.SIGTERM)
    with stop_on_signals(threading.Event()):
        assert signal.getsignal(signal.SIGTERM) is not before
    assert signal.getsignal(signal.SIGTERM) is before
