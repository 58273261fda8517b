"""The history store agent: subscribe to every stream, store it durably, fill gaps, answer ``history/**``.

Its parts, each in a module of its own:

* :class:`~.ingest.HistoryIngest` turns samples into rows and tracks each object's
  sequence numbers (one counter per object over its pose and event streams);
* :class:`~.backfill.Backfiller` asks the object agents' rings for what a jump
  left out, at start for every live object agent, whenever an object agent's
  token appears, when an object is first seen (its whole ring), when the
  database takes writes again after dropping rows, and when a deleted or
  replaced database was opened anew, so a restart of either side loses
  nothing the rings still hold;
* :class:`~.store.HistoryStore` commits the rows in batches into a
  :class:`~.backends.HistoryBackend` (SQLite or PostgreSQL), quarantines rows it
  cannot store, spools while the database refuses writes and checks the
  database's health;
* :class:`~.queries.HistoryQueries` answers ``<prefix>/history/**``;
* :class:`~.scope.HistoryScope` says which rooms the store keeps and which history keys it
  answers: a single room's, or in a building the building's one store (every room without a
  store of its own, ``<site>/building/history/**`` and each kept room's ``history/**``) or a
  room's own.

Liveliness tokens of object agents and terminals go to the ingest (which source
speaks for which object: it judges live samples and the messages of state replies
alike) and start backfills. At close, :meth:`HistoryAgent.quiesce`
waits until nothing has arrived for :data:`QUIET_S` (at most :data:`QUIESCE_MAX_S`)
so a stopping room's last samples are stored; :meth:`HistoryAgent.stop` then
commits and says what it could not store.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from roomsense.agents.runtime import Agent, Bus, GarbageCounter, QueryRefused, Request, reply_json
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import KeyExprError

from .backends import HistoryBackend
from .backfill import Backfiller, MessageCheck
from .gaps import GapTracker
from .ingest import HistoryIngest
from .queries import HistoryQueries
from .scope import HistoryScope, Served
from .store import HistoryStore

log = logging.getLogger(__name__)

TOKEN_KINDS = ("object", "terminal")
"""The agents whose tokens the store follows: those that speak for objects."""
QUIET_S = 0.3
"""At close, the store waits until no sample arrived for this long …"""
QUIESCE_MAX_S = 3.0
"""… but not longer than this."""


class HistoryAgent(Agent):
    """Stores what flows on the room's keys into ``backend`` and serves the history queryable.

    ``scope`` says which rooms it keeps and which history keys it answers (default: the one room of
    ``deployment``, :meth:`HistoryScope.single_room`); with a scope, ``deployment`` is the scope's view.

    The backend is the caller's: it is read when the agent is made (the last
    stored number of every object) and stays open after :meth:`close`.
    ``check`` validates the messages of the object agents' state replies
    (see :data:`~.backfill.MessageCheck`); by default the ingest judges them
    as it judges live samples, and checks that each was published by the agent
    that answered, the one that speaks for the object.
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
        check: MessageCheck | None = None,
        scope: HistoryScope | None = None,
    ) -> None:
        scope = HistoryScope.single_room(deployment) if scope is None else scope
        super().__init__(scope.view, agent_id)
        self.scope = scope
        self.sources_keys = scope.keys
        """The keys tokens and object states are read with (site-wide for a building's stores)."""
        self.backend = backend
        self.garbage = GarbageCounter(log, "history")
        settings = scope.view.history
        self.gaps = GapTracker(backend.last_seqs())
        self.store = HistoryStore(
            backend,
            batch_rows=settings.batch_rows,
            batch_ms=settings.batch_ms,
            spool_rows=settings.spool_rows,
            health_check_s=settings.health_check_s,
            on_dropped=self._rows_dropped,
            on_writable=self._writable_again,
            on_fresh=self._database_is_new,
        )
        self.backfiller = Backfiller(
            scope,
            self.gaps,
            self.store,
            self.garbage,
            enabled=backfill,
            delay_s=backfill_delay_s,
            timeout_s=backfill_timeout_s,
            check=check,
        )
        self.ingest = HistoryIngest(
            scope,
            self.gaps,
            self.store,
            self.garbage,
            on_gap=self.backfiller.request,
            deployment=self.deployment,
        )
        if check is None:
            self.backfiller.check = self.ingest.check_replayed
        known = frozenset(obj.id for obj in self.deployment.objects) | frozenset(self.deployment.visitors)
        known |= frozenset(terminal.id for terminal in self.deployment.terminals)
        zones = tuple(sorted({zone.id for zone in self.deployment.zones}))
        self.queries = {
            served.key: HistoryQueries(
                backend, stats=self.stats, rooms=served.rooms, building=served.building, known=known, zones=zones
            )
            for served in scope.served
        }

    # ---------------------------------------------------------------- hooks

    def declare(self, bus: Bus) -> None:
        self.store.open()
        # Token changes are watched before the ingest asks for the live tokens: none falls between the two.
        tokens = bus.worker(self._on_token, name="history-tokens")
        for kind in TOKEN_KINDS:
            bus.watch_tokens(self.sources_keys.agent(kind, "*"), tokens.push)
        self.ingest.declare(bus)
        for served in self.scope.served:
            bus.serve(served.key, self._answerer(served), name=f"history-queries-{served.room}")
        self.backfiller.start(bus.session)

    def run(self, stop: threading.Event) -> None:
        """Backfill every live object agent, then wait for the stop."""
        if self.backfiller.enabled:
            live = self.backfill_live_objects()
            log.info("history store %s: backfilling %d live objects", self.agent_id, len(live))
        stop.wait()

    def quiesce(self) -> None:
        """Wait for what is on its way: until no sample came for :data:`QUIET_S`, at most :data:`QUIESCE_MAX_S`."""
        deadline = time.monotonic() + QUIESCE_MAX_S
        seen = self.ingest.received
        quiet_since = time.monotonic()
        while (now := time.monotonic()) < deadline:
            if now - quiet_since >= QUIET_S:
                return
            time.sleep(0.02)
            received = self.ingest.received
            if received != seen:
                seen, quiet_since = received, time.monotonic()
        log.info("history store %s: samples still arrive after %.0f s; closing anyway", self.agent_id, QUIESCE_MAX_S)

    def stop(self) -> None:
        self.backfiller.stop()
        self.store.close()

    def describe(self) -> str:
        scope = self.scope.describe()
        return f"{super().describe()}{', ' + scope if scope else ''}, storing into {self.backend.redacted_url}"

    def _answerer(self, served: Served) -> Callable[[Request], None]:
        """The answer function of one history queryable: it replies on the concrete key of its room (a query for
        ``<site>/*/history/…`` gets one reply per queryable, each naming its room)."""
        queries = self.queries[served.key]

        def answer(request: Request) -> None:
            path = served.path_of(request.key)
            if path is None:
                raise QueryRefused(f"key {request.key!r} is not one {served.key} answers")
            if any("*" in chunk for chunk in path):  # as a Zenoh storage answers: one reply per key it matches
                wanted = zenoh.KeyExpr(request.key)
                for concrete in queries.concrete_paths():
                    key = served.reply_key(concrete)
                    if wanted.intersects(zenoh.KeyExpr(key)):
                        reply_json(request.query, key, queries.answer(concrete, request.params))
                return
            reply_json(request.query, served.reply_key(path), queries.answer(path, request.params))

        return answer

    # ---------------------------------------------------------------- tokens

    def _on_token(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            kind, object_id = self.sources_keys.parse_agent_key(key)
        except KeyExprError as exc:
            self.garbage.count(key, "bad token key", str(exc))
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        self.ingest.token_changed(kind, object_id, alive, self.sources_keys.room_of(key) or "")
        if alive and kind == "object":
            self.backfiller.request(object_id)

    # ---------------------------------------------------------------- backfill

    def backfill_live_objects(self, timeout_s: float = 2.0) -> list[str]:
        """Ask every live object agent for what the store misses; returns their ids."""
        return self.backfiller.live_objects(timeout_s)

    def request_backfill(self, object_id: str, *, delay_s: float | None = None) -> None:
        """Ask ``object_id``'s ring for what the store misses, after ``delay_s`` (default: the agent's delay)."""
        self.backfiller.request(object_id, delay_s=delay_s)

    def _rows_dropped(self, object_id: str, seqs: list[int]) -> None:
        """A full spool dropped these numbers of ``object_id``: missing again, asked of its ring later."""
        with self.gaps.lock:
            self.gaps.get(object_id).unsee(seqs)

    def _writable_again(self) -> None:
        asked = self.backfiller.request_missing()
        if asked:
            log.info(
                "history store %s: the database takes writes again; backfilling %d objects", self.agent_id, len(asked)
            )

    def _database_is_new(self) -> None:
        """Another database is open (the old one was deleted or replaced): start from what it holds, refill."""
        last = self.backend.last_seqs()
        with self.gaps.lock:
            self.gaps.reset(last)
        if self.started and self.backfiller.enabled:
            self.backfiller.live_objects()

    # ---------------------------------------------------------------- counters

    @property
    def inserted(self) -> int:
        return self.store.inserted

    @property
    def duplicates(self) -> int:
        return self.store.duplicates

    @property
    def quarantined(self) -> int:
        return self.store.quarantined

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
            "quarantined": self.quarantined,
            "pending": self.ingest.pending + self.store.pending,
            "garbage": dict(self.garbage.by_reason),
            "backfill_requests": self.backfill_requests,
            "backfilled": self.backfilled,
            "lost": self.lost,
            "restarts": self.restarts,
            "lost_events": self.store.lost_events,
            "spool": self.store.spool(),
            **self.store.health.report(),
            **self.ingest.validation_stats(),
        }

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until everything received so far is committed."""
        return self.ingest.drain(timeout) and self.store.flush(timeout)
