"""The building context agent: every room's streams in, each object's room and pose inside, answers out.

It runs on the building's view (:meth:`~roomsense.protocol.building.Building.site_view`, prefix
``<site>/building``, connected to the building router) and follows every room with site-wide keys
(``<site>/*/objects/*/pose`` and ``events``, ``<site>/*/context/events``, ``<site>/*/agents/object/*`` and
``terminal``). Samples and token changes go through one
:class:`~roomsense.agents.runtime.SampleWorker` in batches; :class:`~.intake.Intake` validates them
(the same :class:`~roomsense.protocol.validation.Admission` as a room's context) onto the
:class:`~.state.BuildingState`; room changes are published on ``<site>/building/context/events``.
It answers ``<site>/building/context/**`` (:mod:`.queries`) and, when given an address, KQML
(:mod:`.kqml_provider`). Its :meth:`~BuildingContextAgent.run` first rebuilds the view from the live
agents (:mod:`.rebuild`), then serves KQML, then waits.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import msgspec
import zenoh

from roomsense.agents.runtime import Agent, Bus, GarbageCounter, Item, Request, SampleWorker
from roomsense.agents.runtime.kqml import serve_kqml
from roomsense.agents.runtime.stamps import EventStamps
from roomsense.agents.runtime.watchers import Unwatch, Watcher, Watchers
from roomsense.kqml.server import KqmlServerThread
from roomsense.protocol.building import Building
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.keys import Keys
from roomsense.protocol.validation import Admission

from .intake import TOKEN_KINDS, Intake, TokenChange
from .kqml_provider import BuildingProvider
from .queries import answer
from .rebuild import gather, restore
from .state import BuildingState

log = logging.getLogger(__name__)


REBUILT = frozenset({"pose", "room", "alive"})


def building_view(building: Building) -> Deployment:
    """The building's site view holding every room's objects, terminals and layout.

    Objects move between rooms, so a sample is checked against the whole building: its objects, and
    bounds holding every room's carpets, floors, tag grids and zones (these matter only to the
    validation here, so their ids may repeat across rooms).
    """
    rooms = building.rooms
    return msgspec.structs.replace(
        building.site_view(),
        zones=tuple(zone for room in rooms for zone in room.zones),
        floors=tuple(floor for room in rooms for floor in room.floors),
        tag_grids=tuple(grid for room in rooms for grid in room.tag_grids),
    )


class BuildingContextAgent(Agent):
    """Keeps every object's room and pose across the building; publishes room changes; serves queries and KQML.

    ``kqml_address`` (host, port) makes :meth:`run` serve the building's facilitator there after the
    rebuild; ``None`` serves none.
    """

    kind = "building"
    exclusive = True
    ingest: SampleWorker

    def __init__(
        self,
        building: Building,
        *,
        agent_id: str = "main",
        rebuild_timeout_s: float = 2.0,
        kqml_address: tuple[str, int] | None = None,
        tick_s: float = 0.1,
        lost_after_s: float = 2.0,
    ) -> None:
        """``lost_after_s``: how long an object may be without a token before it is lost (the exit delay that
        lets an agent hand over, dropping its old room's token before declaring the new one)."""
        super().__init__(building_view(building), agent_id)
        self.building = building
        self.rooms_keys = Keys.site_wide(building.site)
        """Keys that match every room (``<site>/*/…``)."""
        self.rebuild_timeout_s = rebuild_timeout_s
        self.kqml_address = kqml_address
        self.tick_s = tick_s
        self.state = BuildingState(
            building.room_ids,
            terminals=(t.id for room in building.rooms for t in room.terminals),
            clock=self._clock,
            seq_base=int(time.time() * 1000),
            lost_after_s=lost_after_s,
        )
        self.lock = threading.RLock()
        """Held while the state is read or changed."""
        self.garbage = GarbageCounter(log, "building")
        self.admission = Admission(self.deployment)
        self._intake = Intake(self.state, building.site, self.garbage, self.admission)
        self.published = 0
        self.provider: BuildingProvider | None = None
        self.kqml_server: KqmlServerThread | None = None
        self._watchers = Watchers()
        self._stamps = EventStamps(lambda: self.session)
        self._ready = threading.Event()
        self._ready.set()
        self._publisher: zenoh.Publisher | None = None

    # ---------------------------------------------------------------- hooks

    def declare(self, bus: Bus) -> None:
        rooms = self.rooms_keys
        self._publisher = bus.publisher(self.keys.context_events(), congestion_control=zenoh.CongestionControl.BLOCK)
        self.ingest = bus.worker(
            batch_handler=self._handle, tick=self._tick, tick_s=self.tick_s, max_pending=500_000, name="building-ingest"
        )
        for key in (rooms.object_pose("*"), rooms.object_events("*"), rooms.context_events()):
            bus.subscribe(key, self.ingest.on_sample)
        for kind in TOKEN_KINDS:
            bus.watch_tokens(rooms.agent(kind, "*"), self._on_token)
        for kind in TOKEN_KINDS:  # the tokens alive now, queued as appearances: samples wait for them
            for reply in bus.session.liveliness().get(rooms.agent(kind, "*"), timeout=self.rebuild_timeout_s):
                if reply.ok is not None:
                    self.ingest.push(TokenChange(str(reply.ok.key_expr), True))
        bus.serve(self.keys.context_queryable(), self._answer, name="building-queries")

    def run(self, stop: threading.Event) -> None:
        """Rebuild from the live agents, serve KQML if asked, then wait for the stop."""
        started = time.monotonic()
        posed = self.rebuild()
        log.info(
            "building context %s up: %d objects placed in %.3f s", self.agent_id, posed, time.monotonic() - started
        )
        if self.kqml_address is not None and not stop.is_set():
            self.serve_kqml(*self.kqml_address)
        stop.wait()

    def stop(self) -> None:
        server, self.kqml_server = self.kqml_server, None
        if server is not None:
            server.stop()
        provider, self.provider = self.provider, None
        if provider is not None:
            provider.close()

    def describe(self) -> str:
        keys = self.keys
        kqml = "no KQML" if self.kqml_address is None else "KQML on {}:{}".format(*self.kqml_address)
        return (
            f"building context agent {self.agent_id} on {keys.prefix}, following rooms"
            f" {', '.join(self.building.room_ids)} ({self.rooms_keys.prefix}/…): queries on"
            f" {keys.context_queryable()}, events on {keys.context_events()}, {kqml}"
        )

    # ---------------------------------------------------------------- KQML

    def serve_kqml(self, host: str | None = None, port: int | None = None) -> KqmlServerThread:
        """Serve the building's facilitator on the live state (default: the building's ``[kqml]``, port 6210).

        ``port`` 0 takes a free port: read it from the returned server.
        """
        if self.kqml_server is not None:
            return self.kqml_server
        self.provider = BuildingProvider(self)
        self.kqml_server = serve_kqml(self.provider, self.deployment, host=host, port=port)
        log.info("building KQML served on %s:%d", self.kqml_server.server.config.host, self.kqml_server.port)
        return self.kqml_server

    # ---------------------------------------------------------------- time

    def _clock(self) -> tuple[float, str]:
        return self._stamps.clock()

    # ---------------------------------------------------------------- rebuild

    def rebuild(self) -> int:
        """Rebuild the view from every room's live agents; returns how many objects got a pose.

        Queries that arrive meanwhile wait for it (up to twice the rebuild timeout).
        """
        self._ready.clear()
        try:
            found = gather(self.session, self.rooms_keys, self.rebuild_timeout_s, self.garbage)
            with self.lock:
                posed = restore(self.state, found, self.garbage, self.admission, time.time())
                self._stamps.clear()
        finally:
            self._ready.set()
        self._notify(REBUILT)
        log.info("building context rebuilt from %d live tokens: %d objects with a pose", len(found.tokens), posed)
        return posed

    # ---------------------------------------------------------------- ingest

    def _on_token(self, sample: zenoh.Sample) -> None:
        self.ingest.push(TokenChange(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    def _handle(self, items: list[Item | TokenChange]) -> None:
        events: list[Any] = []
        with self.lock:
            self._intake.apply(items, events)
            changed = self._take_changed()
        self._publish(events)
        if changed:
            self._notify(changed)

    def _tick(self) -> None:
        with self.lock:
            self._intake.tick()
            changed = self._take_changed()
        if changed:
            self._notify(changed)

    def _take_changed(self) -> frozenset[str]:
        changed = frozenset(self.state.changed)
        self.state.changed.clear()
        return changed

    def _publish(self, events: list[Any]) -> None:
        assert self._publisher is not None
        self.published += self._stamps.put(self._publisher, events)
        for event in events:
            log.info("%s moved from %s to %s", event.object, event.from_room, event.room)

    # ---------------------------------------------------------------- watchers

    def watch(self, callback: Watcher) -> Unwatch:
        """Call ``callback(changed names)`` (``pose``, ``room``, ``alive``) after each batch that changed something."""
        return self._watchers.add(callback)

    def _notify(self, changed: frozenset[str]) -> None:
        self._watchers.notify(changed)

    # ---------------------------------------------------------------- queries

    def _answer(self, request: Request) -> Any:
        return self.query(request.path[1:], request.params)

    def query(self, path: list[str], params: dict[str, str]) -> Any:
        """The answer to ``<site>/building/context/<path>``, once a running rebuild is done."""
        self._ready.wait(self.rebuild_timeout_s * 2)
        with self.lock:
            return answer(self.state, path, params, stats=self.stats)

    def stats(self) -> dict[str, Any]:
        """The agent's counters (``context/stats``; the caller holds :attr:`lock`)."""
        return {
            "received": self.ingest.received,
            "dropped": self.ingest.dropped,
            "pending": self.ingest.pending,
            "published": self.published,
            "room_events": {room: dict(types) for room, types in sorted(self._intake.room_events.items())},
            "garbage": dict(self.garbage.by_reason),
            "refused": self.garbage.snapshot(),
            **self.admission.stats(),
        }
