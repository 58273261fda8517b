"""The history store agent: subscribe to every stream, store it durably, fill gaps, answer ``history/**``.

Its parts, each in a module of its own:

* :class:`~.ingest.HistoryIngest` turns samples into rows and tracks each object's
  sequence numbers (one counter per object over its pose and event streams);
* :class:`~.backfill.Backfiller` asks the object agents' rings for what a jump
  left out, at start for every live object agent, whenever an object agent's
  token appears and when an object is first seen (its whole ring), so a restart
  of either side loses nothing the rings still hold;
* :class:`~.store.HistoryStore` commits the rows in batches into a
  :class:`~.backends.HistoryBackend` (SQLite or PostgreSQL);
* :class:`~.queries.HistoryQueries` answers ``<prefix>/history/**``.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from roomsense.agents.runtime import Agent, Bus, GarbageCounter, Request
from roomsense.protocol.deployment import Deployment

from .backends import HistoryBackend
from .backfill import Backfiller
from .gaps import GapTracker
from .ingest import HistoryIngest
from .queries import HistoryQueries
from .store import HistoryStore

log = logging.getLogger(__name__)


class HistoryAgent(Agent):
    """Stores what flows on the room's keys into ``backend`` and serves the history queryable.

    The backend is the caller's: it is read when the agent is made (the last
    stored number of every object) and stays open after :meth:`close`.
    """

    kind = "history"

    def __init__(
        self,
        deployment: Deployment,
        backend: HistoryBackend,
        *,
        agent_id: str = "main",
        backfill: bool = True,
        backfill_delay_s: float = 0.2,
        backfill_timeout_s: float = 3.0,
    ) -> None:
        super().__init__(deployment, agent_id)
        self.backend = backend
        self.garbage = GarbageCounter(log, "history")
        settings = deployment.history
        self.store = HistoryStore(backend, batch_rows=settings.batch_rows, batch_ms=settings.batch_ms)
        gaps = GapTracker(backend.last_seqs())
        self.backfiller = Backfiller(
            self.keys,
            gaps,
            self.store,
            self.garbage,
            enabled=backfill,
            delay_s=backfill_delay_s,
            timeout_s=backfill_timeout_s,
        )
        self.ingest = HistoryIngest(self.keys, gaps, self.store, self.garbage, on_gap=self.backfiller.request)
        self.queries = HistoryQueries(backend, stats=self.stats)

    # ---------------------------------------------------------------- hooks

    def declare(self, bus: Bus) -> None:
        self.store.open()
        self.ingest.declare(bus)
        bus.serve(self.keys.history_queryable(), self._answer, name="history-queries")
        self.backfiller.declare(bus)

    def run(self, stop: threading.Event) -> None:
        """Backfill every live object agent, then wait for the stop."""
        if self.backfiller.enabled:
            live = self.backfill_live_objects()
            log.info("history store %s: backfilling %d live objects", self.agent_id, len(live))
        stop.wait()

    def stop(self) -> None:
        self.backfiller.stop()
        self.store.close()

    def describe(self) -> str:
        return f"{super().describe()}, storing into {self.backend.redacted_url}"

    def _answer(self, request: Request) -> bytes:
        return self.queries.answer(request.path[1:], request.params)

    # ---------------------------------------------------------------- backfill

    def backfill_live_objects(self, timeout_s: float = 2.0) -> list[str]:
        """Ask every live object agent for what the store misses; returns their ids."""
        return self.backfiller.live_objects(timeout_s)

    def request_backfill(self, object_id: str, *, delay_s: float | None = None) -> None:
        """Ask ``object_id``'s ring for what the store misses, after ``delay_s`` (default: the agent's delay)."""
        self.backfiller.request(object_id, delay_s=delay_s)

    # ---------------------------------------------------------------- counters

    @property
    def inserted(self) -> int:
        return self.store.inserted

    @property
    def duplicates(self) -> int:
        return self.store.duplicates

    @property
    def backfill_requests(self) -> int:
        return self.backfiller.requests

    @property
    def backfilled(self) -> int:
        return self.backfiller.backfilled

    @property
    def lost(self) -> int:
        return self.backfiller.lost

    @property
    def restarts(self) -> int:
        return self.backfiller.restarts

    def stats(self) -> dict[str, Any]:
        return {
            "received": self.ingest.received,
            "dropped": self.ingest.dropped,
            "inserted": self.inserted,
            "duplicates": self.duplicates,
            "pending": self.ingest.pending + self.store.pending,
            "garbage": dict(self.garbage.by_reason),
            "backfill_requests": self.backfill_requests,
            "backfilled": self.backfilled,
            "lost": self.lost,
            "restarts": self.restarts,
        }

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until everything received so far is committed."""
        return self.ingest.drain(timeout) and self.store.flush(timeout)
