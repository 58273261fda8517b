"""KqmlReporter: object agents' context events as KQML tells, with reconnection and a bounded queue."""

from __future__ import annotations

from functools import partial

from roomsense.kqml.memory import MemoryProvider
from roomsense.kqml.reporter import KqmlReporter

from ..support.network import free_port
from ..support.waiting import eventually
from .conftest import RunningServer

wait_until = partial(eventually, timeout=10.0, interval=0.01)


def test_reports_arrive_as_tells_in_order(make_server) -> None:
    provider = MemoryProvider(functional={"pose": 1})
    running = make_server(provider)
    with KqmlReporter("127.0.0.1", running.port, "stand") as reporter:
        reporter.report(("pose", "stand", 42.75, 35.6, 90.0))
        reporter.report(("object-placed", "stand", 42.7, 35.6, 90))
        for x in range(50):
            reporter.report(("pose", "stand", float(x), 35.6, 90.0))
        assert wait_until(lambda: provider.all_facts("pose") == [("stand", 49.0, 35.6, 90.0)])
        assert "stand" in running.on_loop(running.server.facilitator.registered_names)
    assert provider.all_facts("object-placed") == [("stand", 42.7, 35.6, 90)]
    assert reporter.sent == 52 and reporter.dropped == 0 and reporter.errors_received == 0


def test_refused_reports_are_logged_and_counted(make_server) -> None:
    running = make_server(MemoryProvider(predicates=("pose",)))
    with KqmlReporter("127.0.0.1", running.port, "stand") as reporter:
        assert reporter.report(("teleported", "stand"))
        assert wait_until(lambda: reporter.errors_received == 1)
        assert reporter.report(("pose", "stand", float("nan"), 0.0, 0.0)) is False
    assert "unknown predicate 'teleported'" in reporter.last_error
    assert reporter.rejected == 1 and reporter.sent == 1


def test_drops_oldest_while_down_and_reconnects_with_backoff() -> None:
    port = free_port()
    reporter = KqmlReporter("127.0.0.1", port, "stand", queue_limit=5, backoff_initial=0.02, backoff_max=0.1)
    try:
        for x in range(8):  # returns at once although nothing listens
            reporter.report(("pose", "stand", float(x), 0.0, 0.0))
        assert wait_until(lambda: reporter.dropped == 3 and reporter.pending == 5)
        provider = MemoryProvider()
        running = RunningServer(provider, port=port)
        try:
            assert wait_until(lambda: len(provider.all_facts("pose")) == 5)
            assert [fact[1] for fact in provider.all_facts("pose")] == [3.0, 4.0, 5.0, 6.0, 7.0]
        finally:
            running.stop()
        first_connects = reporter.connects
        running = RunningServer(provider, port=port)  # the facilitator restarts: the reporter comes back
        try:
            assert wait_until(lambda: reporter.connects > first_connects or reporter.pending == 0)
            reporter.report(("pose", "stand", 99.0, 0.0, 0.0))
            assert wait_until(lambda: ("stand", 99.0, 0.0, 0.0) in provider.all_facts("pose"))
        finally:
            reporter.close()
            running.stop()
    finally:
        reporter.close()
