"""The context-management agent: Zenoh in, :class:`~.state.ContextState` inside, context events and queries out.

Samples and token changes go through one :class:`~roomsense.agents.runtime.SampleWorker`
in batches; :class:`~.intake.Intake` decodes them onto the state under the
agent's lock, the derived events are published on ``<prefix>/context/events``
in order, and watchers learn which predicates changed (once per batch). Facing is
evaluated on the worker's tick, every ``facing_tick_s``, for the objects that
moved.

The agent's :meth:`~ContextAgent.run` first rebuilds the state from the live
agents (:mod:`.rebuild`) instead of waiting for the next move, then serves the
KQML facilitator when it was given an address, then waits. A rebuild is silent:
derived events are only published for changes after it.

Sequence numbers of context events start at the agent's start time in
milliseconds since the Unix epoch, so a restarted agent continues above the
numbers of its previous run and the history store keeps both.

Every sample is admitted by the agent's :class:`~roomsense.protocol.validation.Admission`
before it counts (see :mod:`.intake`): refusals are counted per reason and key and
shown in ``context/stats`` with the samples held for a token and the objects that
more than one source tried to speak for.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import zenoh

from roomsense.agents.runtime import Agent, Bus, GarbageCounter, Item, Replies, Request, SampleWorker
from roomsense.agents.runtime.kqml import serve_kqml
from roomsense.agents.runtime.stamps import EventStamps
from roomsense.agents.runtime.watchers import Unwatch, Watcher, Watchers
from roomsense.kqml.server import KqmlServerThread
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.validation import Admission

from .errors import QueryError
from .intake import Intake, TokenChange
from .kqml_provider import ZenohContextProvider
from .queries import answer, concrete_keys
from .rebuild import TOKEN_KINDS, gather, restore
from .state import ContextState

log = logging.getLogger(__name__)

REBUILT = frozenset({"pose", "in-zone", "near", "facing", "alive", "location"})
"""The predicates a rebuild may change."""


class ContextAgent(Agent):
    """Keeps the room's context from the live streams; publishes derived events; serves ``context/**`` and KQML.

    ``kqml_address`` (host, port) makes :meth:`run` serve the KQML facilitator there
    after the rebuild; ``None`` serves none. ``validate=False`` takes every sample as it
    comes, without the admission's checks (only for measuring what they cost).
    """

    kind = "context"
    ingest: SampleWorker
    """The worker that takes the streams off Zenoh's thread (its counters are the agent's)."""

    def __init__(
        self,
        deployment: Deployment,
        *,
        agent_id: str = "main",
        facing_tick_s: float = 0.05,
        rebuild_timeout_s: float = 2.0,
        kqml_address: tuple[str, int] | None = None,
        validate: bool = True,
    ) -> None:
        super().__init__(deployment, agent_id)
        self.facing_tick_s = facing_tick_s
        self.rebuild_timeout_s = rebuild_timeout_s
        self.kqml_address = kqml_address
        self.state = ContextState.for_deployment(deployment, clock=self._clock, seq_base=int(time.time() * 1000))
        self.lock = threading.RLock()
        """Held while the state is read or changed."""
        self.garbage = GarbageCounter(log, "context")
        self.published = 0
        self.provider: ZenohContextProvider | None = None
        self.kqml_server: KqmlServerThread | None = None
        self.admission: Admission | None = Admission(deployment) if validate else None
        """What every sample goes through before it counts (``None``: nothing, see ``validate``)."""
        self._intake = Intake(self.state, self.keys, self.garbage, self.admission)
        self._watchers = Watchers()
        self._stamps = EventStamps(lambda: self.session)
        self._ready = threading.Event()
        self._ready.set()
        self._session: zenoh.Session | None = None
        self._publisher: zenoh.Publisher | None = None

    # ---------------------------------------------------------------- hooks

    def declare(self, bus: Bus) -> None:
        keys = self.keys
        self._session = bus.session
        self._publisher = bus.publisher(keys.context_events(), congestion_control=zenoh.CongestionControl.BLOCK)
        self.ingest = bus.worker(
            batch_handler=self._handle,
            tick=self._tick,
            tick_s=self.facing_tick_s,
            max_pending=500_000,
            name="context-ingest",
        )
        for key in (keys.object_pose("*"), keys.object_events("*"), keys.floor_events("*"), keys.floor_occupancy("*")):
            bus.subscribe(key, self.ingest.on_sample)
        for kind in TOKEN_KINDS:
            bus.watch_tokens(keys.agent(kind, "*"), self._on_token)
        if self.admission is not None:
            self._learn_tokens(bus)
        bus.serve(keys.context_queryable(), self._answer, name="context-queries")

    def _learn_tokens(self, bus: Bus) -> None:
        """The tokens alive now, queued as appearances (the watch sees only changes): samples wait for them."""
        for kind in TOKEN_KINDS:
            for reply in bus.session.liveliness().get(bus.keys.agent(kind, "*"), timeout=self.rebuild_timeout_s):
                if reply.ok is not None:
                    self.ingest.push(TokenChange(str(reply.ok.key_expr), True))

    def run(self, stop: threading.Event) -> None:
        """Rebuild from the live agents, serve KQML if asked, then wait for the stop."""
        started = time.monotonic()
        restored = self.rebuild()
        log.info(
            "context agent %s up: %d objects restored in %.3f s", self.agent_id, restored, time.monotonic() - started
        )
        if self.kqml_address is not None and not stop.is_set():
            self.serve_kqml(*self.kqml_address)
        stop.wait()

    def stop(self) -> None:
        """End every relation (its inputs are closed: nothing comes after), then stop the KQML facilitator."""
        if self._publisher is not None:
            with self.lock:
                ended = self.state.end_everything()
            self._publish(ended)
            if ended:
                log.info("context agent %s stopping: %d relations ended", self.agent_id, len(ended))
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
            f"context agent {self.agent_id} on {keys.prefix}: queries on {keys.context_queryable()},"
            f" events on {keys.context_events()}, {kqml}"
        )

    # ---------------------------------------------------------------- KQML

    def serve_kqml(self, host: str | None = None, port: int | None = None) -> KqmlServerThread:
        """Serve the facilitator and bridge on the live state (default address: the deployment's ``[kqml]``).

        It stops with the agent. ``port`` 0 takes a free port: read it from the returned server.
        """
        if self.kqml_server is not None:
            return self.kqml_server
        self.provider = ZenohContextProvider(self)
        self.kqml_server = serve_kqml(self.provider, self.deployment, host=host, port=port)
        log.info("KQML served on %s:%d", self.kqml_server.server.config.host, self.kqml_server.port)
        return self.kqml_server

    # ---------------------------------------------------------------- time

    def _clock(self) -> tuple[float, str]:
        return self._stamps.clock()

    # ---------------------------------------------------------------- rebuild

    def rebuild(self) -> int:
        """Rebuild the state from the live agents; returns how many objects got a pose back.

        Queries that arrive while it runs wait for it (up to twice the rebuild timeout).
        """
        self._ready.clear()
        try:
            room = gather(self.session, self.keys, self.rebuild_timeout_s, self.garbage)
            with self.lock:
                restored = restore(self.state, room, self.keys, self.garbage, self.admission, time.time())
                self._stamps.clear()
                announced = self.state.announce_everything()
        finally:
            self._ready.set()
        if self._publisher is not None:
            self._publish(announced)
        self._watchers.notify(REBUILT)
        log.info("context rebuilt from %d live agents: %d objects with a pose", len(room.tokens), restored)
        return restored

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
            self._watchers.notify(changed)

    def _tick(self) -> None:
        provider = self.provider
        if provider is not None:
            provider.check_reporters()
        with self.lock:
            self._intake.tick()
            events = self.state.evaluate_facing()
            changed = self._take_changed()
        self._publish(events)
        if changed:
            self._watchers.notify(changed)

    def _take_changed(self) -> frozenset[str]:
        changed = frozenset(self.state.changed)
        self.state.changed.clear()
        return changed

    def _publish(self, events: list[Any]) -> None:
        assert self._publisher is not None
        self.published += self._stamps.put(self._publisher, events)

    # ---------------------------------------------------------------- watchers

    def watch(self, callback: Watcher) -> Unwatch:
        """Call ``callback(changed predicates)`` after each batch that changed something."""
        return self._watchers.add(callback)

    # ---------------------------------------------------------------- queries

    def _answer(self, request: Request) -> Any:
        path = request.path[1:]
        if any("*" in chunk for chunk in path):
            return self._every_key(request.key, request.params)
        return self.query(path, request.params)

    def _every_key(self, asked: str, params: dict[str, str]) -> Replies:
        """A wildcard get (``context/**``, ``context/objects/*``): one reply per concrete key it matches."""
        wanted = zenoh.KeyExpr(asked)
        base = f"{self.keys.prefix}/context"
        self._ready.wait(self.rebuild_timeout_s * 2)
        replies = Replies()
        with self.lock:
            for path in concrete_keys(self.state):
                key = "/".join((base, *path))
                if wanted.intersects(zenoh.KeyExpr(key)):
                    replies.append((key, answer(self.state, path, params, stats=self.stats)))
        return replies

    def query(self, path: list[str], params: dict[str, str]) -> Any:
        """The answer to ``<prefix>/context/<path>`` (see :mod:`.queries`), once a running rebuild is done."""
        self._ready.wait(self.rebuild_timeout_s * 2)
        with self.lock:
            if path[:1] == ["sources"]:
                return self._sources(path[1:])
            return answer(self.state, path, params, stats=self.stats)

    def _sources(self, rest: list[str]) -> Any:
        """``context/sources/<id>``: the session (Zenoh id) the agent takes the object's samples from, or ""."""
        if len(rest) != 1:
            raise QueryError("ask context/sources/<object id>")
        source = "" if self.admission is None else self.admission.sources.source_of(rest[0])
        return {"object": rest[0], "source": source}

    def stats(self) -> dict[str, Any]:
        """The agent's counters (``context/stats``; the caller holds :attr:`lock`)."""
        admission = {} if self.admission is None else self.admission.stats()
        return {
            "received": self.ingest.received,
            "dropped": self.ingest.dropped,
            "pending": self.ingest.pending,
            "published": self.published,
            "garbage": dict(self.garbage.by_reason),
            "refused": self.garbage.snapshot(),
            "rooms": {"left": self.state.left, "entered": self.state.entered},
            **admission,
        }
