"""The history store agent: subscribe to every stream, store it durably, fill gaps, answer ``history/**``.

Sequence numbers are tracked per object across its pose and event streams
(one counter per object). A jump opens a gap; shortly after, the store asks
the object's agent for what it still holds (``objects/<id>/state?since=<n>;kind=all``)
and stores the replies like live samples; numbers the ring no longer holds
are counted as lost. The same backfill runs on start for every live object
agent, whenever an object agent's liveliness token appears and when an object
is first seen (its whole ring), so a restart of either side loses nothing that
the rings still hold.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import msgspec
import zenoh

from roomsense.agents.context.garbage import GarbageCounter
from roomsense.agents.context.ingest import BatchIngest, Item
from roomsense.agents.service import ServiceAgent, decode_from_object
from roomsense.agents.session import JSON_ENCODING, SampleWorker, declare_token
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import DecodeError, KeyExprError
from roomsense.protocol.messages import ContextEvent, FloorEvent, ObjectEvent, Pose

from .backend import HistoryBackend
from .errors import HistoryQueryError
from .gaps import GapTracker
from .queries import HistoryQueries
from .records import PoseRow, Row, event_row, pose_row
from .sqlite import BatchWriter

log = logging.getLogger(__name__)

StateMessage = Pose | ObjectEvent
RESTART_JUMP = 10_000
"""A sequence jump wider than this is an object agent's restart (its numbers start at its start time in ms)."""


class StateReply(msgspec.Struct, forbid_unknown_fields=False):
    """The part of an object agent's state reply the store needs."""

    object: str
    messages: list[StateMessage] = []
    seq: int | None = None


_state_reply = msgspec.json.Decoder(StateReply)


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
OBJECT_CHANNEL = 50_000
"""Samples of the object streams Zenoh may hold for the store before it holds the publishers back."""


class HistoryAgent(ServiceAgent):
    """Stores what flows on the room's keys into ``backend`` and serves the history queryable."""

    kind = "history"
    query_error = HistoryQueryError
    log = log

    def __init__(
        self,
        deployment: Deployment,
        session: zenoh.Session,
        backend: HistoryBackend,
        *,
        agent_id: str = "main",
        backfill: bool = True,
        backfill_delay_s: float = 0.2,
        backfill_timeout_s: float = 3.0,
    ) -> None:
        self.keys = deployment.keys
        self.session = session
        self.backend = backend
        self.agent_id = agent_id
        self._prefix_len = len(self.keys.prefix) + 1
        self.garbage = GarbageCounter(log, "history")
        self.queries = HistoryQueries(backend, stats=self.stats)
        self.inserted = 0
        self.duplicates = 0
        self.backfill_requests = 0
        self.backfilled = 0
        self.lost = 0
        self.restarts = 0
        self._gaps = GapTracker(backend.last_seqs())
        self._gaps_lock = threading.Lock()
        self._backfill_enabled = backfill
        self._backfill_delay_s = backfill_delay_s
        self._backfill_timeout_s = backfill_timeout_s
        self._backfill_wanted: dict[str, float] = {}
        self._backfill_cond = threading.Condition()
        self._closing = False
        history = deployment.history
        self.writer: BatchWriter[Row] = BatchWriter(
            self._write, batch_rows=history.batch_rows, batch_ms=history.batch_ms, name="history-writer"
        )
        self.ingest = BatchIngest(self._handle, name="history-ingest")
        self._query_worker = SampleWorker(self._answer, maxsize=1000, name="history-queries")
        keys = self.keys
        self._subscribers = [
            session.declare_subscriber(key, self.ingest) for key in (keys.context_events(), keys.floor_events("*"))
        ]
        # The object streams are the bulk: they skip the callback, and a full batch is committed by the thread
        # that decoded it. Poses and events share one channel (objects/<id>/pose and …/events are all that is
        # published there), so they are handled, and committed, in the order each object sent them: a kill
        # between two commits leaves no hole below the last stored number.
        self._object_subscriber = session.declare_subscriber(
            f"{keys.prefix}/objects/*/*", zenoh.handlers.FifoChannel(OBJECT_CHANNEL)
        )
        self.ingest.pull(self._object_subscriber)
        self._queryable = session.declare_queryable(keys.history_queryable(), self._query_worker)
        self._backfiller = threading.Thread(target=self._backfill_loop, name="history-backfill", daemon=True)
        self._backfiller.start()
        self._token_subscriber = session.liveliness().declare_subscriber(keys.agent("object", "*"), self._on_token)
        self._token = declare_token(session, keys.agent("history", agent_id))

    # ---------------------------------------------------------------- start-up

    def backfill_live_objects(self, timeout_s: float = 2.0) -> list[str]:
        """Ask every live object agent for what the store misses; returns their ids."""
        ids: list[str] = []
        for reply in self.session.liveliness().get(self.keys.agent("object", "*"), timeout=timeout_s):
            if reply.ok is None:
                continue
            try:
                ids.append(self.keys.parse_agent_key(str(reply.ok.key_expr))[1])
            except KeyExprError as exc:
                self.garbage.count(str(reply.ok.key_expr), "bad token key", str(exc))
        for object_id in ids:
            self.request_backfill(object_id, delay_s=0.0)
        return ids

    def _on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            _, object_id = self.keys.parse_agent_key(str(sample.key_expr))
        except KeyExprError as exc:
            self.garbage.count(str(sample.key_expr), "bad token key", str(exc))
            return
        self.request_backfill(object_id)

    # ---------------------------------------------------------------- ingest

    def _handle(self, items: list[Item]) -> None:
        """Decode, track sequence numbers, store; runs on the ingest's worker and on its object-stream puller."""
        row_of = self._row
        rows = [row for row in map(row_of, items) if row is not None]
        opened: list[str] = []
        with self._gaps_lock:
            see = self._gaps.see
            tracked = self._gaps.objects
            for row in rows:
                if type(row) is PoseRow:
                    object_id, seq = row[0], row[1]
                elif row.stream == "object":
                    object_id, seq = row.object, row.seq
                else:
                    continue
                gaps = tracked.get(object_id)
                if gaps is not None and gaps.last is not None and seq == gaps.last + 1:
                    gaps.last = seq  # the next number in order: no gap opens or closes
                elif see(object_id, seq):
                    opened.append(object_id)
        self.writer.submit_many(rows, write_full=True)
        for object_id in dict.fromkeys(opened):
            self.request_backfill(object_id)

    def _row(self, item: Item) -> Row | None:
        key = item.key
        path = key[self._prefix_len :]
        fmt = codec.format_of(item.encoding)
        if path.startswith("objects/") and path.endswith("/pose") and path.count("/") == 2:  # the bulk, first
            object_id = path[8:-5]
            try:
                pose = decode_from_object(item.payload, LivePose, fmt, object_id, "pose")
            except DecodeError as exc:
                self.garbage.count(key, "undecodable payload", str(exc))
                return None
            return pose_row(pose, self._json(item.payload, pose, fmt), item.arrival)
        parts = path.split("/")
        try:
            if len(parts) == 3 and parts[0] == "objects":
                object_id, stream = parts[1], parts[2]
                if stream == "events":
                    event = decode_from_object(item.payload, ObjectEvent, fmt, object_id, "event")
                    return event_row("object", object_id, event, self._json(item.payload, event, fmt), item.arrival)
            elif parts == ["context", "events"]:
                event = codec.decode(item.payload, ContextEvent, fmt)
                return event_row("context", "context", event, self._json(item.payload, event, fmt), item.arrival)
            elif len(parts) == 3 and parts[0] == "floor" and parts[2] == "events":
                event = codec.decode(item.payload, FloorEvent, fmt)
                return event_row("floor", parts[1], event, self._json(item.payload, event, fmt), item.arrival)
        except DecodeError as exc:
            self.garbage.count(key, "undecodable payload", str(exc))
            return None
        self.garbage.count(key, "unexpected key")
        return None

    @staticmethod
    def _json(payload: bytes, message: Any, fmt: str) -> bytes:
        return payload if fmt == "json" else codec.encode(message)

    def _write(self, rows: list[Row]) -> None:
        new = self.backend.write(rows)
        self.inserted += new
        self.duplicates += len(rows) - new

    # ---------------------------------------------------------------- backfill

    def request_backfill(self, object_id: str, *, delay_s: float | None = None) -> None:
        if not self._backfill_enabled:
            return
        due = time.monotonic() + (self._backfill_delay_s if delay_s is None else delay_s)
        with self._backfill_cond:
            self._backfill_wanted[object_id] = min(due, self._backfill_wanted.get(object_id, due))
            self._backfill_cond.notify()

    def _backfill_loop(self) -> None:
        while True:
            with self._backfill_cond:
                while not self._closing:
                    now = time.monotonic()
                    due = [o for o, t in self._backfill_wanted.items() if t <= now]
                    if due:
                        for object_id in due:
                            del self._backfill_wanted[object_id]
                        break
                    wait = min(self._backfill_wanted.values(), default=now + 1.0) - now
                    self._backfill_cond.wait(max(0.001, wait))
                if self._closing:
                    return
            for object_id in due:
                try:
                    self._backfill(object_id)
                except Exception:
                    log.exception("backfill of %s failed", object_id)

    def _backfill(self, object_id: str) -> None:
        with self._gaps_lock:
            since = self._gaps.get(object_id).backfill_since()
        self.backfill_requests += 1
        selector = f"{self.keys.object_state(object_id)}?since={since};kind=all"
        rows: list[Row] = []
        ring_last: int | None = None
        arrival = time.time()
        for reply in self.session.get(selector, timeout=self._backfill_timeout_s):
            if reply.ok is None:
                log.info("backfill of %s: the agent answered an error: %s", object_id, reply.err.payload.to_bytes())
                continue
            try:
                state = _state_reply.decode(reply.ok.payload.to_bytes())
            except (msgspec.DecodeError, msgspec.ValidationError) as exc:
                self.garbage.count(str(reply.ok.key_expr), "undecodable state reply", str(exc))
                continue
            ring_last = state.seq
            for message in state.messages:
                if message.object != object_id:
                    self.garbage.count(str(reply.ok.key_expr), "state reply names another object", message.object)
                    continue
                payload = codec.encode(message)
                if isinstance(message, Pose):
                    rows.append(pose_row(message, payload, arrival))
                else:
                    rows.append(event_row("object", object_id, message, payload, arrival))
        with self._gaps_lock:
            for row in rows:
                self._gaps.see(object_id, row.seq)
            gaps = self._gaps.get(object_id)
            gaps.fresh = False
            before = [list(span) for span in gaps.missing]
            if ring_last is not None:
                gaps.give_up(ring_last)
        self.writer.submit_many(rows)
        self.backfilled += len(rows)
        self._count_unrecovered(object_id, before, gaps.missing)
        if rows:
            log.info("backfill of %s since %d: %d messages", object_id, since, len(rows))

    def _count_unrecovered(self, object_id: str, before: list[list[int]], after: list[list[int]]) -> None:
        """Numbers a backfill could not recover: small ranges are lost messages, huge ones restarts.

        An object agent numbers from its start time in milliseconds, so its restart
        shows as a jump of at least the downtime in ms; a range wider than
        :data:`RESTART_JUMP` is counted in ``restarts``, not in ``lost``.
        """
        kept = {(lo, hi) for lo, hi in after}
        for lo, hi in before:
            if (lo, hi) in kept:
                continue
            still = [span for span in after if lo <= span[0] and span[1] <= hi]
            unrecovered = (hi - lo + 1) - sum(h - lo_ + 1 for lo_, h in still) if still else hi - lo + 1
            if unrecovered <= 0:
                continue
            if hi - lo + 1 > RESTART_JUMP:
                self.restarts += 1
                log.info("%s: its sequence jumped by %d (its agent restarted)", object_id, hi - lo + 1)
            else:
                self.lost += unrecovered
                log.warning("backfill of %s: %d sequence numbers are no longer in its ring", object_id, unrecovered)

    # ---------------------------------------------------------------- queries

    def _reply(self, query: zenoh.Query, key: str, path: list[str], params: dict[str, str]) -> None:
        query.reply(key, self.queries.answer(path, params), encoding=JSON_ENCODING)

    # ---------------------------------------------------------------- state

    def stats(self) -> dict[str, Any]:
        return {
            "received": self.ingest.received,
            "dropped": self.ingest.dropped,
            "inserted": self.inserted,
            "duplicates": self.duplicates,
            "pending": self.ingest.pending + self.writer.pending,
            "garbage": dict(self.garbage.by_reason),
            "backfill_requests": self.backfill_requests,
            "backfilled": self.backfilled,
            "lost": self.lost,
            "restarts": self.restarts,
        }

    def flush(self, timeout: float = 10.0) -> bool:
        """Wait until everything received so far is committed."""
        return self.ingest.drain(timeout) and self.writer.flush(timeout)

    def close(self) -> None:
        self._undeclare((*self._subscribers, self._token_subscriber, self._queryable, self._token))
        with self._backfill_cond:
            self._closing = True
            self._backfill_cond.notify()
        self._backfiller.join(5.0)
        self.ingest.close()  # stores what the object channel still holds before it goes
        self._undeclare((self._object_subscriber,))
        self.writer.close()
        self._query_worker.close()
