"""A stopping store stores what it was sent before it stopped: its quiesce waits for what is still on its way."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import zenoh

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends.sqlite import SqliteBackend
from roomsense.protocol.deployment import Deployment


def test_the_last_samples_before_a_stop_are_stored(
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    sqlite_backend: SqliteBackend,
    wait: Any,
) -> None:
    store = HistoryAgent(deployment, sqlite_backend, backfill=False).start(sessions())  # no ring to fall back on
    try:
        movers = [scripted(name) for name in ("a", "b", "c")]
        for obj in movers:
            obj.place(1.0, 1.0)
        wait(lambda: all(sqlite_backend.seqs(o.object_id) for o in movers), what="the routes to the store")
        for i in range(1500):
            for obj in movers:
                obj.place(float(i % 300), 2.0 + i % 2)
    finally:
        store.close()  # at once: the last samples are still on their way
    for obj in movers:
        assert sqlite_backend.seqs(obj.object_id) == [m.seq for m in obj.agent.ring.snapshot(-1)["messages"]]
    assert store.store.pending == 0
