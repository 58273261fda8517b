"""The context-management agent: Zenoh in, :class:`~.state.ContextState` inside, context events and queries out.

Samples are batched off Zenoh's receive path (:class:`~.ingest.BatchIngest`);
the worker decodes them, updates the state under a lock, publishes the derived
events on ``<prefix>/context/events`` in order, and tells watchers which
predicates changed (once per batch). Facing is evaluated on the worker every
``facing_tick_s`` for the objects that moved.

On start the agent rebuilds its state from the object agents themselves (the
liveliness tokens, then one ``objects/*/state`` get, and the floors'
``floor/*/state``) instead of waiting for the next move; a rebuild is silent:
derived events are only published for changes after it.

Sequence numbers of context events start at the agent's start time in
milliseconds since the Unix epoch, so a restarted agent continues above the
numbers of its previous run and the history store keeps both.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import msgspec
import zenoh

from roomsense.agents.service import ServiceAgent, decode_from_object
from roomsense.agents.session import SampleWorker, declare_token, reply_json
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import DecodeError, KeyExprError
from roomsense.protocol.messages import FloorEvent, ObjectEvent, Occupancy, Pose

from .errors import QueryError
from .garbage import GarbageCounter
from .ingest import BatchIngest, Item
from .queries import answer
from .state import ContextState

log = logging.getLogger(__name__)

Watcher = Callable[[frozenset[str]], None]
_TOKEN_PUT = "liveliness/put"
_TOKEN_DELETE = "liveliness/delete"


class StateSnapshot(msgspec.Struct, forbid_unknown_fields=False):
    """The part of an object agent's state reply used for a rebuild."""

    object: str
    pose: Pose | None = None
    messages: list[Pose | ObjectEvent] = []


_snapshot = msgspec.json.Decoder(StateSnapshot)


class FloorSnapshot(msgspec.Struct, forbid_unknown_fields=False):
    """The part of a floor agent's ``floor/<id>/state`` reply used for a rebuild."""

    floor: str
    occupancy: Occupancy | None = None


_floor_snapshot = msgspec.json.Decoder(FloorSnapshot)


class ContextAgent(ServiceAgent):
    """Keeps the room's context from the live streams; publishes derived events; serves ``context/**``."""

    kind = "context"
    query_error = QueryError
    log = log

    def __init__(
        self,
        deployment: Deployment,
        session: zenoh.Session,
        *,
        agent_id: str = "main",
        facing_tick_s: float = 0.05,
        rebuild_timeout_s: float = 2.0,
    ) -> None:
        self.deployment = deployment
        self.keys = deployment.keys
        self.session = session
        self.agent_id = agent_id
        self._prefix_len = len(self.keys.prefix) + 1
        self._stamps: dict[str, zenoh.Timestamp] = {}
        self.state = ContextState.for_deployment(deployment, clock=self._clock, seq_base=int(time.time() * 1000))
        self.lock = threading.RLock()
        self.garbage = GarbageCounter(log, "context")
        self.published = 0
        self._watchers: list[Watcher] = []
        self._watch_lock = threading.Lock()
        self._rebuild_timeout_s = rebuild_timeout_s
        self._ready = threading.Event()
        self._ready.set()
        self._publisher = session.declare_publisher(
            self.keys.context_events(), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.ingest = BatchIngest(self._handle, tick=self._tick, tick_s=facing_tick_s, name="context-ingest")
        self._query_worker = SampleWorker(self._answer, maxsize=1000, name="context-queries")
        keys = self.keys
        self._subscribers = [
            session.declare_subscriber(key, self.ingest)
            for key in (
                keys.object_pose("*"),
                keys.object_events("*"),
                keys.floor_events("*"),
                keys.floor_occupancy("*"),
            )
        ]
        liveliness = session.liveliness()
        self._token_subscribers = [
            liveliness.declare_subscriber(keys.agent(kind, "*"), self._on_token) for kind in ("object", "terminal")
        ]
        self._queryable = session.declare_queryable(keys.context_queryable(), self._query_worker)
        self._token = declare_token(session, keys.agent("context", agent_id))

    # ---------------------------------------------------------------- time

    def _clock(self) -> tuple[float, str]:
        timestamp = self.session.new_timestamp()
        hlc = str(timestamp)
        self._stamps[hlc] = timestamp
        return timestamp.get_time_as_ntp64().as_secs_f64(), hlc

    # ---------------------------------------------------------------- rebuild

    def rebuild(self) -> int:
        """Rebuild the state from the live object agents; returns how many objects got a pose back.

        Tokens and state replies are gathered first and applied in one step, so a
        query sees the state either before or after the rebuild, never half of it;
        queries that arrive before the first rebuild ends wait for it.
        """
        self._ready.clear()
        try:
            tokens: list[tuple[str, str]] = []
            for kind in ("object", "terminal"):
                selector = self.keys.agent(kind, "*")
                for reply in self.session.liveliness().get(selector, timeout=self._rebuild_timeout_s):
                    if reply.ok is not None:
                        tokens.append((kind, str(reply.ok.key_expr)))
            snapshots: list[StateSnapshot] = []
            replies = self.session.get(
                self.keys.object_state("*"), timeout=self._rebuild_timeout_s, consolidation=zenoh.ConsolidationMode.NONE
            )
            for reply in replies:
                if reply.ok is None:
                    continue
                try:
                    snapshots.append(_snapshot.decode(reply.ok.payload.to_bytes()))
                except (msgspec.DecodeError, msgspec.ValidationError) as exc:
                    self.garbage.count(str(reply.ok.key_expr), "undecodable state reply", str(exc))
            floors: list[Occupancy] = []
            for reply in self.session.get(self.keys.floor("*", "state"), timeout=self._rebuild_timeout_s):
                if reply.ok is None:
                    continue
                try:
                    floor = _floor_snapshot.decode(reply.ok.payload.to_bytes())
                except (msgspec.DecodeError, msgspec.ValidationError) as exc:
                    self.garbage.count(str(reply.ok.key_expr), "undecodable floor state", str(exc))
                    continue
                if floor.occupancy is not None:
                    floors.append(floor.occupancy)
            with self.lock:
                for occupancy in floors:
                    self.state.apply_occupancy(occupancy)
                restored = self._restore(tokens, snapshots)
        finally:
            self._ready.set()
        self._notify(frozenset({"pose", "in-zone", "near", "facing", "alive", "location"}))
        log.info("context rebuilt from %d live agents: %d objects with a pose", len(tokens), restored)
        return restored

    def _restore(self, tokens: list[tuple[str, str]], snapshots: list[StateSnapshot]) -> int:
        state = self.state
        for kind, key in tokens:
            try:
                state.set_token(self.keys.parse_agent_key(key)[1], True, kind=kind)
            except KeyExprError as exc:
                self.garbage.count(key, "bad token key", str(exc))
        restored: set[str] = set()
        for snapshot in snapshots:
            after = -1
            if snapshot.pose is not None:
                state.update_pose(snapshot.pose)
                after = snapshot.pose.seq
            for message in snapshot.messages:
                if not isinstance(message, Pose) and message.seq > after:
                    state.apply_object_event(message)
            if snapshot.object in state and state.tracked(snapshot.object).pose is not None:
                restored.add(snapshot.object)
        state.evaluate_facing()
        state.changed.clear()
        self._stamps.clear()
        return len(restored)

    # ---------------------------------------------------------------- ingest

    def _on_token(self, sample: zenoh.Sample) -> None:
        kind = _TOKEN_PUT if sample.kind == zenoh.SampleKind.PUT else _TOKEN_DELETE
        self.ingest.push(Item(str(sample.key_expr), b"", kind, time.time()))

    def _handle(self, items: list[Item]) -> None:
        events: list[Any] = []
        with self.lock:
            for item in items:
                try:
                    self._apply(item, events)
                except (DecodeError, KeyExprError) as exc:
                    self.garbage.count(item.key, "undecodable payload", str(exc))
            changed = self._take_changed()
        self._publish(events)
        if changed:
            self._notify(changed)

    def _apply(self, item: Item, events: list[Any]) -> None:
        key = item.key
        parts = key[self._prefix_len :].split("/")
        if item.encoding in (_TOKEN_PUT, _TOKEN_DELETE):
            kind, object_id = self.keys.parse_agent_key(key)
            events.extend(self.state.set_token(object_id, item.encoding == _TOKEN_PUT, kind=kind))
            return
        if len(parts) != 3:
            self.garbage.count(key, "unexpected key")
            return
        fmt = codec.format_of(item.encoding)
        head, name, stream = parts
        state = self.state
        if head == "objects":
            if stream == "pose":
                pose = decode_from_object(item.payload, Pose, fmt, name, "pose")
                events.extend(state.update_pose(pose, item.arrival))
                return
            if stream == "events":
                event = decode_from_object(item.payload, ObjectEvent, fmt, name, "event")
                events.extend(state.apply_object_event(event, item.arrival))
                return
        elif head == "floor":
            if stream == "events":
                state.apply_floor_event(codec.decode(item.payload, FloorEvent, fmt))
                return
            if stream == "occupancy":
                state.apply_occupancy(codec.decode(item.payload, Occupancy, fmt))
                return
        self.garbage.count(key, "unexpected key")

    def _tick(self) -> None:
        with self.lock:
            events = self.state.evaluate_facing()
            changed = self._take_changed()
        self._publish(events)
        if changed:
            self._notify(changed)

    def _take_changed(self) -> frozenset[str]:
        changed = frozenset(self.state.changed)
        self.state.changed.clear()
        return changed

    def _publish(self, events: list[Any]) -> None:
        for event in events:
            payload = codec.encode(event)
            timestamp = self._stamps.pop(event.hlc, None) or self.session.new_timestamp()
            self._publisher.put(payload, encoding=codec.encoding_for(event), timestamp=timestamp)
            self.published += 1
        if len(self._stamps) > 10_000:
            self._stamps.clear()

    # ---------------------------------------------------------------- watchers

    def watch(self, callback: Watcher) -> Callable[[], None]:
        """Call ``callback(changed predicates)`` after each batch that changed something."""
        with self._watch_lock:
            self._watchers.append(callback)

        def unwatch() -> None:
            with self._watch_lock:
                if callback in self._watchers:
                    self._watchers.remove(callback)

        return unwatch

    def _notify(self, changed: frozenset[str]) -> None:
        with self._watch_lock:
            watchers = list(self._watchers)
        for callback in watchers:
            try:
                callback(changed)
            except Exception:
                log.exception("context watcher failed")

    # ---------------------------------------------------------------- queries

    def query(self, path: list[str], params: dict[str, str]) -> Any:
        self._ready.wait(self._rebuild_timeout_s * 2)
        with self.lock:
            return answer(self.state, path, params, stats=self.stats)

    def _reply(self, query: zenoh.Query, key: str, path: list[str], params: dict[str, str]) -> None:
        reply_json(query, key, self.query(path, params))

    def stats(self) -> dict[str, Any]:
        return {
            "received": self.ingest.received,
            "dropped": self.ingest.dropped,
            "pending": self.ingest.pending,
            "published": self.published,
            "garbage": dict(self.garbage.by_reason),
        }

    # ---------------------------------------------------------------- lifetime

    def close(self) -> None:
        self._undeclare((*self._subscribers, *self._token_subscribers, self._queryable, self._token, self._publisher))
        self.ingest.close()
        self._query_worker.close()
