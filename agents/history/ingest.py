"""From samples to rows: what the store listens to, decoding, and the sequence numbers seen per object.

The object streams (``objects/<id>/pose`` and ``…/events``) are the bulk: they
skip the callback (a FIFO channel emptied by the worker's puller, see
:meth:`~roomsense.agents.runtime.Bus.pull`) and a full batch is committed by the
thread that decoded it. Poses and events share one channel, so they are handled,
and committed, in the order each object sent them: a kill between two commits
leaves no hole below the last stored number. Context and floor events come
through a callback, on the same worker.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import msgspec

from roomsense.agents.runtime import Bus, GarbageCounter, Item, SampleWorker, decode_object_message
from roomsense.protocol import codec
from roomsense.protocol.errors import DecodeError, KeyExprError
from roomsense.protocol.keys import Keys
from roomsense.protocol.messages import ContextEvent, FloorEvent, ObjectEvent, Pose

from .gaps import GapTracker
from .records import EventRow, PoseRow, Row, event_row, pose_row
from .store import HistoryStore

log = logging.getLogger(__name__)

OBJECT_CHANNEL = 50_000
"""Samples of the object streams Zenoh may hold for the store before it holds the publishers back."""
CALLBACK_PENDING = 500_000
"""Context and floor events the worker may queue before it drops (and counts) new ones."""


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
    first time) in a batch, after the batch was submitted.
    """

    def __init__(
        self,
        keys: Keys,
        gaps: GapTracker,
        store: HistoryStore,
        garbage: GarbageCounter,
        on_gap: Callable[[str], None],
    ) -> None:
        self.keys = keys
        self.gaps = gaps
        self.store = store
        self.garbage = garbage
        self._on_gap = on_gap
        self._object_stream = keys.object_stream
        self._context_events = keys.context_events()
        self.worker: SampleWorker | None = None

    def declare(self, bus: Bus) -> None:
        """Subscribe to the context and floor events, pull the object streams; one worker handles both."""
        keys = self.keys
        worker = bus.worker(batch_handler=self.handle, max_pending=CALLBACK_PENDING, name="history-ingest")
        for key in (keys.context_events(), keys.floor_events("*")):
            bus.subscribe(key, worker.on_sample)
        bus.pull(f"{keys.prefix}/objects/*/*", worker, capacity=OBJECT_CHANNEL)
        self.worker = worker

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
        """Decode, track sequence numbers, store; runs on the worker and on its object-stream puller."""
        rows = [row for row in map(self.row, items) if row is not None]
        opened = self._track(rows)
        self.store.submit(rows, write_full=True)
        for object_id in opened:
            self._on_gap(object_id)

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

    def row(self, item: Item) -> Row | None:
        """The row of one sample, or ``None`` (counted as garbage) when it cannot be stored."""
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
