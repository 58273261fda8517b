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

API for the agent: ``HistoryIngest(keys, gaps, store, garbage, on_gap, *, deployment=None)``;
``token_changed(kind, object_id, alive)`` from the liveliness handler of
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
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import DecodeError, KeyExprError
from roomsense.protocol.keys import Keys
from roomsense.protocol.messages import ContextEvent, FloorEvent, ObjectEvent, Pose
from roomsense.protocol.validation import Admission, Released, SampleRefused

from .gaps import GapTracker
from .records import EventRow, PoseRow, Row, event_row, pose_row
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
        keys: Keys,
        gaps: GapTracker,
        store: HistoryStore,
        garbage: GarbageCounter,
        on_gap: Callable[[str], None],
        *,
        deployment: Deployment | None = None,
    ) -> None:
        self.keys = keys
        self.gaps = gaps
        self.store = store
        self.garbage = garbage
        self._on_gap = on_gap
        self._object_stream = keys.object_stream
        self._context_events = keys.context_events()
        self.worker: SampleWorker | None = None
        self.admission: Admission | None = None if deployment is None else Admission(deployment)
        """What every sample goes through before it is stored (``None``: nothing)."""
        self._lock = threading.Lock()
        """Held while the admission is used: samples come on two threads, token changes on a third."""

    def declare(self, bus: Bus) -> None:
        """Subscribe to the context and floor events, pull the object streams; one worker handles both."""
        keys = self.keys
        worker = bus.worker(
            batch_handler=self.handle,
            tick=self.expire,
            tick_s=EXPIRE_EVERY_S,
            max_pending=CALLBACK_PENDING,
            name="history-ingest",
        )
        for key in (keys.context_events(), keys.floor_events("*")):
            bus.subscribe(key, worker.on_sample)
        bus.pull(f"{keys.prefix}/objects/*/*", worker, capacity=OBJECT_CHANNEL)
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
                try:
                    _, object_id = self.keys.parse_agent_key(str(reply.ok.key_expr))
                except KeyExprError as exc:
                    self.garbage.count(str(reply.ok.key_expr), "bad token key", str(exc))
                    continue
                self.token_changed(kind, object_id, True)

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
        object_stream = self._object_stream
        live_pose = admission.live_pose
        admitted_row = self._admitted_row
        count = self.garbage.count
        with self._lock:
            for item in items:
                key = item.key
                stream = object_stream(key)
                if stream is not None and stream[1] == "pose" and item.encoding.startswith(_JSON_POSE):
                    payload = item.payload
                    try:
                        pose = live_pose(stream[0], payload, LivePose, "json", item.hlc, now, key, item)
                    except SampleRefused as exc:
                        count(key, exc.reason, str(exc))
                        continue
                    if pose is not None:
                        append(pose_row(pose, payload, item.arrival))
                    continue
                row = admitted_row(item, now)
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

    def token_changed(self, kind: str, object_id: str, alive: bool) -> None:
        """``agents/<kind>/<object_id>`` appeared or went; rows held for the object are stored when it appeared."""
        admission = self.admission
        if admission is None:
            return
        with self._lock:
            released = admission.token(kind, object_id, alive, time.time())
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
                rows.append(pose_row(message, _json(held.payload, message, fmt), held.arrival))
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

    def _admitted_row(self, item: Item, now: float) -> Row | None:
        """The row of one sample that counts now, or ``None`` (refused and counted, or held); the caller locks."""
        admission = self.admission
        assert admission is not None
        key = item.key
        decode = admission.validator.decode
        fmt = codec.format_of(item.encoding)
        stream = self._object_stream(key)
        try:
            if stream is not None:
                object_id, name = stream
                if name == "pose":  # not JSON (the JSON ones are admitted in handle)
                    payload, arrival = item.payload, item.arrival
                    pose = admission.live_pose(object_id, payload, LivePose, fmt, item.hlc, now, key=key, item=item)
                    return None if pose is None else pose_row(pose, _json(payload, pose, fmt), arrival)
                if name == "events":
                    event = decode(item.payload, ObjectEvent, fmt, object_id=object_id, noun="event")
                    row = event_row("object", object_id, event, _json(item.payload, event, fmt), item.arrival)
                    return row if admission.event(object_id, event, item.hlc, now, key=key, item=row) else None
            elif key == self._context_events:
                event = decode(item.payload, ContextEvent, fmt)
                admission.stream_event(event, item.hlc, now)
                return event_row("context", "context", event, _json(item.payload, event, fmt), item.arrival)
            else:
                floor_id = self._floor_of(key)
                if floor_id is not None:
                    event = decode(item.payload, FloorEvent, fmt)
                    admission.stream_event(event, item.hlc, now)
                    return event_row("floor", floor_id, event, _json(item.payload, event, fmt), item.arrival)
        except SampleRefused as exc:
            self.garbage.count(key, exc.reason, str(exc))
            return None
        self.garbage.count(key, "unexpected key")
        return None

    def row(self, item: Item) -> Row | None:
        """The row of one sample without validation, or ``None`` (counted as garbage) when it cannot be decoded."""
        key = item.key
        fmt = codec.format_of(item.encoding)
        stream = self._object_stream(key)
        try:
            if stream is not None:
                object_id, name = stream
                if name == "pose":  # the bulk, first
                    pose = decode_object_message(item.payload, LivePose, fmt, object_id, "pose")
                    return pose_row(pose, _json(item.payload, pose, fmt), item.arrival)
                if name == "events":
                    event = decode_object_message(item.payload, ObjectEvent, fmt, object_id, "event")
                    return event_row("object", object_id, event, _json(item.payload, event, fmt), item.arrival)
            elif key == self._context_events:
                event = codec.decode(item.payload, ContextEvent, fmt)
                return event_row("context", "context", event, _json(item.payload, event, fmt), item.arrival)
            else:
                floor_id = self._floor_of(key)
                if floor_id is not None:
                    event = codec.decode(item.payload, FloorEvent, fmt)
                    return event_row("floor", floor_id, event, _json(item.payload, event, fmt), item.arrival)
        except DecodeError as exc:
            self.garbage.count(key, "undecodable payload", str(exc))
            return None
        self.garbage.count(key, "unexpected key")
        return None

    def _floor_of(self, key: str) -> str | None:
        """The floor id of ``<prefix>/floor/<id>/events``, else ``None``."""
        try:
            parts = self.keys.relative(key)
        except KeyExprError:
            return None
        return parts[1] if len(parts) == 3 and parts[0] == "floor" and parts[2] == "events" else None


def _json(payload: bytes, message: Any, fmt: str) -> bytes:
    """What is stored: the payload as it came when it is JSON, else the message encoded as JSON."""
    return payload if fmt == "json" else codec.encode(message)
