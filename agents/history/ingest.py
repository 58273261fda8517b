"""From samples to rows: what the store listens to, decoding, and the sequence numbers seen per object.

The object streams (``objects/<id>/pose`` and ``…/events``) are the bulk: they
skip the callback (a FIFO channel emptied by the worker's puller, see
:meth:`~roomsense.agents.runtime.Bus.pull`) and a full batch is committed by the
thread that decoded it. Poses and events share one channel, so they are handled,
and committed, in the order each object sent them: a kill between two commits
leaves no hole below the last stored number. Context and floor events come
through a callback, on the same worker.

With a deployment, every sample goes through the ingest's
:class:`~roomsense.protocol.validation.Admission` before it becomes a row: a refused
one is counted per reason and key in the agent's garbage counter; one whose object's
token is not known yet is held until :meth:`HistoryIngest.token_changed` reports
it (then stored) or for a few seconds (then refused: the backfill recovers it from
the object's ring when its token comes). The backfill checks the messages of state
replies with :meth:`HistoryIngest.check_replayed`, against the same sources.

Every row gets the room of the key its sample came under (``<site>/<room>/…``); a sample of a
room the store does not keep (:class:`~.scope.HistoryScope`) is counted as an unexpected key, except
the building's own (``<site>/building/context/events``, which ``<site>/*/context/events`` matches: the
building context's events are not a room's samples, and are left alone).
An object's token is tracked per room: when an object moves, its token under the new room's
prefix may appear before or after the old one goes, and the object is spoken for by the same
source throughout.

API for the agent: ``HistoryIngest(scope, gaps, store, garbage, on_gap, *, deployment=None)``;
``token_changed(kind, object_id, alive, room)`` from the liveliness handler of
``agents/object/*`` and ``agents/terminal/*`` (and for every token a liveliness get
found); ``check_replayed(object_id, message, replier) -> reason | None`` (a
``MessageCheck``); ``validation_stats()`` for ``history/stats``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import msgspec
import zenoh

from roomsense.agents.runtime import Bus, GarbageCounter, Item, SampleWorker, decode_object_message
from roomsense.protocol import codec
from roomsense.protocol.building import BUILDING_ROOM
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import DecodeError, KeyExprError
from roomsense.protocol.messages import ContextEvent, FloorEvent, ObjectEvent, Pose
from roomsense.protocol.validation import Admission, Released, SampleRefused

from .gaps import GapTracker
from .records import EventRow, PoseRow, Row, event_row, pose_row
from .scope import HistoryScope
from .store import HistoryStore

log = logging.getLogger(__name__)

OBJECT_CHANNEL = 50_000
"""Samples of the object streams Zenoh may hold for the store before it holds the publishers back."""
CALLBACK_PENDING = 500_000
"""Context and floor events the worker may queue before it drops (and counts) new ones."""
EXPIRE_EVERY_S = 0.5
"""How often held samples whose token did not come are refused."""
TOKEN_KINDS = ("object", "terminal")
"""The agents that speak for objects: their tokens bind sources to objects."""
_JSON_POSE = f"{codec.MIME['json']};{codec.SCHEMA_PREFIX}pose"
"""``application/json;roomsense/pose``: the encoding of the samples that are most of the traffic."""


def _untracked_copy(kind: type[msgspec.Struct]) -> type[msgspec.Struct]:
    """``kind`` with the same name, fields, tag and validation, but not tracked by the garbage collector.

    Live poses are decoded into it: at tens of thousands a second, tracked
    structs cost the collector more than the decoding itself.
    """
    config = kind.__struct_config__
    fields = [
        (f.name, f.type) if f.default is msgspec.NODEFAULT else (f.name, f.type, f.default)
        for f in msgspec.structs.fields(kind)
    ]
    return msgspec.defstruct(
        kind.__name__,
        fields,
        tag=config.tag,
        tag_field=config.tag_field,
        forbid_unknown_fields=config.forbid_unknown_fields,
        gc=False,
        frozen=True,
    )


LivePose = _untracked_copy(Pose)


class HistoryIngest:
    """Turns samples into rows, tracks each object's sequence numbers and hands the rows to the store.

    ``on_gap(object_id)`` is called for every object whose numbers jumped (or that was seen for the
    first time) in a batch, after the batch was submitted. With a ``deployment`` every sample is
    validated (see the module); without one, samples are stored as they come.
    """

    def __init__(
        self,
        scope: HistoryScope,
        gaps: GapTracker,
        store: HistoryStore,
        garbage: GarbageCounter,
        on_gap: Callable[[str], None],
        *,
        deployment: Deployment | None = None,
    ) -> None:
        self.scope = scope
        self.keys = scope.keys
        self.gaps = gaps
        self.store = store
        self.garbage = garbage
        self._on_gap = on_gap
        self._site = scope.view.site
        self._rooms = frozenset(scope.rooms)
        self.worker: SampleWorker | None = None
        self.admission: Admission | None = None if deployment is None else Admission(deployment)
        """What every sample goes through before it is stored (``None``: nothing)."""
        self._lock = threading.Lock()
        """Held while the admission is used: samples come on two threads, token changes on a third."""

    def declare(self, bus: Bus) -> None:
        """Subscribe to the context and floor events, pull the object streams; one worker handles both."""
        worker = bus.worker(
            batch_handler=self.handle,
            tick=self.expire,
            tick_s=EXPIRE_EVERY_S,
            max_pending=CALLBACK_PENDING,
            name="history-ingest",
        )
        objects, events = self.scope.subscriptions()
        for key in events:
            bus.subscribe(key, worker.on_sample)
        for key in objects:
            bus.pull(key, worker, capacity=OBJECT_CHANNEL)
        self.worker = worker
        self.learn_tokens(bus.session)

    def learn_tokens(self, session: zenoh.Session, timeout_s: float = 2.0) -> None:
        """Ask for the live object agents' and terminals' tokens (the token watch sees only changes)."""
        if self.admission is None:
            return
        for kind in TOKEN_KINDS:
            for reply in session.liveliness().get(self.keys.agent(kind, "*"), timeout=timeout_s):
                if reply.ok is None:
                    continue
                key = str(reply.ok.key_expr)
                try:
                    _, object_id = self.keys.parse_agent_key(key)
                except KeyExprError as exc:
                    self.garbage.count(key, "bad token key", str(exc))
                    continue
                self.token_changed(kind, object_id, True, self.keys.room_of(key) or "")

    # ---------------------------------------------------------------- counters

    @property
    def received(self) -> int:
        return 0 if self.worker is None else self.worker.received

    @property
    def dropped(self) -> int:
        return 0 if self.worker is None else self.worker.dropped

    @property
    def pending(self) -> int:
        return 0 if self.worker is None else self.worker.pending

    def drain(self, timeout: float = 10.0) -> bool:
        """Wait until every sample received so far has been handled; False on timeout."""
        return self.worker is None or self.worker.drain(timeout)

    # ---------------------------------------------------------------- handling

    def handle(self, items: list[Item]) -> None:
        """Decode, validate, track sequence numbers, store; runs on the worker and on its object-stream puller.

        A JSON pose, the bulk, is admitted in the loop itself; everything else by :meth:`_admitted_row`.
        """
        admission = self.admission
        if admission is None:
            self._store([row for row in map(self.row, items) if row is not None], write_full=True)
            return
        now = time.time()
        rows: list[Row] = []
        append = rows.append
        site, rooms = self._site, self._rooms
        live_pose = admission.live_pose
        admitted_row = self._admitted_row
        count = self.garbage.count
        with self._lock:
            for item in items:
                key = item.key
                parts = key.split("/")
                if (
                    len(parts) == 5
                    and parts[4] == "pose"
                    and parts[2] == "objects"
                    and parts[1] in rooms
                    and parts[0] == site
                    and item.encoding.startswith(_JSON_POSE)
                ):
                    payload = item.payload
                    try:
                        pose = live_pose(parts[3], payload, LivePose, "json", item.hlc, now, key, item)
                    except SampleRefused as exc:
                        count(key, exc.reason, str(exc))
                        continue
                    if pose is not None:
                        append(pose_row(pose, payload, item.arrival, parts[1]))
                    continue
                row = admitted_row(item, now, parts)
                if row is not None:
                    append(row)
            self._notices()
        self._store(rows, write_full=True)

    def _store(self, rows: list[Row], *, write_full: bool = False) -> None:
        opened = self._track(rows)
        self.store.submit(rows, write_full=write_full)
        for object_id in opened:
            self._on_gap(object_id)

    # ---------------------------------------------------------------- tokens and held samples

    def token_changed(self, kind: str, object_id: str, alive: bool, room: str = "") -> None:
        """``<site>/<room>/agents/<kind>/<object_id>`` appeared or went; rows held for the object are stored when it
        appeared.

        Each room's token counts on its own: an object that moves holds one under its new room before or after
        the old one goes, and stays spoken for by its source while either lives.
        """
        admission = self.admission
        if admission is None:
            return
        with self._lock:
            released = admission.token(f"{kind} in {room}" if room else kind, object_id, alive, time.time())
        self._release(released)

    def _release(self, released: Released) -> None:
        for key, refused in released.refused:
            self.garbage.count(key, refused.reason, str(refused))
        rows: list[Row] = []
        for message, held in released.accepted:
            if isinstance(held, EventRow):
                rows.append(held)
            else:  # a pose, held with its sample
                fmt = codec.format_of(held.encoding)
                room = held.key.split("/")[1]
                rows.append(pose_row(message, _json(held.payload, message, fmt), held.arrival, room))
        if rows:
            self._store(rows)

    def expire(self) -> None:
        """Refuse the held rows whose object's token did not come in time (the worker's tick)."""
        admission = self.admission
        if admission is None:
            return
        with self._lock:
            refused = admission.expire(time.time()) if admission.held else []
            self._notices()
        for key, why in refused:
            self.garbage.count(key, why.reason, str(why))

    def _notices(self) -> None:
        assert self.admission is not None
        for notice in self.admission.sources.take_notices():
            log.error("history: %s", notice)

    def check_replayed(self, object_id: str, message: Pose | Any, replier: str | None) -> str | None:
        """Why a message of ``object_id``'s state reply (answered by ``replier``) is refused, or ``None``.

        The reason is one of :data:`roomsense.protocol.validation.REASONS`; the caller counts it.
        """
        admission = self.admission
        if admission is None:
            return None
        try:
            with self._lock:
                admission.replayed(object_id, message, time.time(), replier=replier)
        except SampleRefused as refused:
            log.debug("history: a message of %s's state reply is refused: %s", object_id, refused)
            return refused.reason
        return None

    def validation_stats(self) -> dict[str, Any]:
        """``refused`` (per reason: count and top keys), ``held`` and ``conflicts``, for ``history/stats``."""
        refused = {"refused": self.garbage.snapshot()}
        if self.admission is None:
            return refused
        with self._lock:
            return {**refused, **self.admission.stats()}

    def _track(self, rows: list[Row]) -> list[str]:
        """The objects whose numbers opened a gap in ``rows`` (each once)."""
        opened: list[str] = []
        gaps = self.gaps
        with gaps.lock:
            see = gaps.see
            tracked = gaps.objects
            for row in rows:
                if type(row) is PoseRow:
                    object_id, seq = row[0], row[1]
                elif isinstance(row, EventRow) and row.stream == "object":
                    object_id, seq = row.object, row.seq
                else:
                    continue
                object_gaps = tracked.get(object_id)
                if object_gaps is not None and object_gaps.last is not None and seq == object_gaps.last + 1:
                    object_gaps.last = seq  # the next number in order: no gap opens or closes
                elif see(object_id, seq):
                    opened.append(object_id)
        return list(dict.fromkeys(opened))

    def _admitted_row(self, item: Item, now: float, parts: list[str]) -> Row | None:
        """The row of one sample that counts now, or ``None`` (refused and counted, or held); the caller locks.

        ``parts`` are the chunks of the sample's key.
        """
        admission = self.admission
        assert admission is not None
        key = item.key
        decode = admission.validator.decode
        fmt = codec.format_of(item.encoding)
        route = self._route(key, parts)
        if route is None:
            return None
        room, family, name = route
        try:
            if family == "objects":
                object_id = name
                if parts[4] == "pose":  # not JSON (the JSON ones are admitted in handle)
                    payload, arrival = item.payload, item.arrival
                    pose = admission.live_pose(object_id, payload, LivePose, fmt, item.hlc, now, key=key, item=item)
                    return None if pose is None else pose_row(pose, _json(payload, pose, fmt), arrival, room)
                event = decode(item.payload, ObjectEvent, fmt, object_id=object_id, noun="event")
                row = event_row("object", object_id, event, _json(item.payload, event, fmt), item.arrival, room)
                return row if admission.event(object_id, event, item.hlc, now, key=key, item=row) else None
            if family == "context":
                event = decode(item.payload, ContextEvent, fmt)
                admission.stream_event(event, item.hlc, now)
                return event_row("context", "context", event, _json(item.payload, event, fmt), item.arrival, room)
            event = decode(item.payload, FloorEvent, fmt)
            admission.stream_event(event, item.hlc, now)
            return event_row("floor", name, event, _json(item.payload, event, fmt), item.arrival, room)
        except SampleRefused as exc:
            self.garbage.count(key, exc.reason, str(exc))
            return None

    def row(self, item: Item) -> Row | None:
        """The row of one sample without validation, or ``None`` (counted as garbage) when it cannot be decoded."""
        key = item.key
        fmt = codec.format_of(item.encoding)
        parts = key.split("/")
        route = self._route(key, parts)
        if route is None:
            return None
        room, family, name = route
        try:
            if family == "objects":
                if parts[4] == "pose":  # the bulk, first
                    pose = decode_object_message(item.payload, LivePose, fmt, name, "pose")
                    return pose_row(pose, _json(item.payload, pose, fmt), item.arrival, room)
                event = decode_object_message(item.payload, ObjectEvent, fmt, name, "event")
                return event_row("object", name, event, _json(item.payload, event, fmt), item.arrival, room)
            if family == "context":
                event = codec.decode(item.payload, ContextEvent, fmt)
                return event_row("context", "context", event, _json(item.payload, event, fmt), item.arrival, room)
            event = codec.decode(item.payload, FloorEvent, fmt)
            return event_row("floor", name, event, _json(item.payload, event, fmt), item.arrival, room)
        except DecodeError as exc:
            self.garbage.count(key, "undecodable payload", str(exc))
            return None

    def _route(self, key: str, parts: list[str]) -> tuple[str, str, str] | None:
        """``(room, family, id)`` of a key the store takes: ``objects`` (an object's ``pose`` or ``events``),
        ``context`` (``context/events``) or ``floor`` (``floor/<id>/events``); else ``None``, counted."""
        if len(parts) < 4 or parts[0] != self._site or not parts[1]:
            self.garbage.count(key, "unexpected key")
            return None
        room = parts[1]
        if room not in self._rooms:
            if room != BUILDING_ROOM:  # the building's own events (its context's) are not a room's samples
                self.garbage.count(key, "unexpected key", f"room {room!r} is not one this store keeps")
            return None
        family = parts[2]
        if len(parts) == 5 and family == "objects" and parts[3] and parts[4] in ("pose", "events"):
            return room, family, parts[3]
        if len(parts) == 4 and family == "context" and parts[3] == "events":
            return room, family, "context"
        if len(parts) == 5 and family == "floor" and parts[3] and parts[4] == "events":
            return room, family, parts[3]
        self.garbage.count(key, "unexpected key")
        return None


def _json(payload: bytes, message: Any, fmt: str) -> bytes:
    """What is stored: the payload as it came when it is JSON, else the message encoded as JSON."""
    return payload if fmt == "json" else codec.encode(message)
