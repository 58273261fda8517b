"""Gap repair: asking object agents' rings for the numbers the store missed, on a thread of its own.

A gap (a jump in an object's numbers), a first sight of an object and an
object agent's liveliness token appearing all ask for a backfill; shortly
after (``delay_s``, so a burst of asks makes one query) the thread queries
``objects/<id>/state?since=<n>;kind=all`` and stores the replies like live
samples. Numbers the ring no longer holds are counted as lost; a jump wider
than :data:`RESTART_JUMP` is the object agent's restart instead.
"""

from __future__ import annotations

import logging
import threading
import time

import msgspec
import zenoh

from roomsense.agents.runtime import AgentError, Bus, GarbageCounter
from roomsense.protocol import codec
from roomsense.protocol.errors import KeyExprError
from roomsense.protocol.keys import Keys
from roomsense.protocol.messages import ObjectEvent, Pose

from .gaps import GapTracker
from .records import Row, event_row, pose_row
from .store import HistoryStore

log = logging.getLogger(__name__)

RESTART_JUMP = 10_000
"""A sequence jump wider than this is an object agent's restart (its numbers start at its start time in ms)."""


class StateReply(msgspec.Struct, forbid_unknown_fields=False):
    """The part of an object agent's state reply the store needs."""

    object: str
    messages: list[Pose | ObjectEvent] = []
    seq: int | None = None


_state_reply = msgspec.json.Decoder(StateReply)


class Backfiller:
    """Fills the gaps of :class:`~.gaps.GapTracker` from the object agents' rings."""

    def __init__(
        self,
        keys: Keys,
        gaps: GapTracker,
        store: HistoryStore,
        garbage: GarbageCounter,
        *,
        enabled: bool = True,
        delay_s: float = 0.2,
        timeout_s: float = 3.0,
    ) -> None:
        self.keys = keys
        self.gaps = gaps
        self.store = store
        self.garbage = garbage
        self.enabled = enabled
        self.delay_s = delay_s
        self.timeout_s = timeout_s
        self.requests = 0
        """State queries sent."""
        self.backfilled = 0
        """Messages the replies held (stored, or counted as duplicates when the store had them)."""
        self.lost = 0
        """Numbers no ring held any more."""
        self.restarts = 0
        """Jumps wider than :data:`RESTART_JUMP`: an object agent that restarted."""
        self._session: zenoh.Session | None = None
        self._wanted: dict[str, float] = {}
        self._cond = threading.Condition()
        self._closing = False
        self._thread: threading.Thread | None = None

    def declare(self, bus: Bus) -> None:
        """Watch object agents' tokens and start the thread (nothing when backfill is off)."""
        self._session = bus.session
        if not self.enabled:
            return
        with self._cond:
            self._closing = False
        bus.watch_tokens(self.keys.agent("object", "*"), self._on_token)
        self._thread = threading.Thread(target=self._loop, name="history-backfill", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread once the backfill it may be running is done."""
        with self._cond:
            self._closing = True
            self._cond.notify()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(self.timeout_s + 2.0)

    # ---------------------------------------------------------------- asking

    def request(self, object_id: str, *, delay_s: float | None = None) -> None:
        """Backfill ``object_id`` after ``delay_s`` (default: :attr:`delay_s`); asks coalesce per object."""
        if not self.enabled:
            return
        due = time.monotonic() + (self.delay_s if delay_s is None else delay_s)
        with self._cond:
            self._wanted[object_id] = min(due, self._wanted.get(object_id, due))
            self._cond.notify()

    def live_objects(self, timeout_s: float = 2.0) -> list[str]:
        """Ask every live object agent (by its liveliness token) for what the store misses; returns their ids."""
        if self._session is None:
            raise AgentError("the history agent is not started (call start(session) first)")
        ids: list[str] = []
        for reply in self._session.liveliness().get(self.keys.agent("object", "*"), timeout=timeout_s):
            if reply.ok is None:
                continue
            try:
                ids.append(self.keys.parse_agent_key(str(reply.ok.key_expr))[1])
            except KeyExprError as exc:
                self.garbage.count(str(reply.ok.key_expr), "bad token key", str(exc))
        for object_id in ids:
            self.request(object_id, delay_s=0.0)
        return ids

    def _on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            _, object_id = self.keys.parse_agent_key(str(sample.key_expr))
        except KeyExprError as exc:
            self.garbage.count(str(sample.key_expr), "bad token key", str(exc))
            return
        self.request(object_id)

    # ---------------------------------------------------------------- the thread

    def _loop(self) -> None:
        while True:
            with self._cond:
                while not self._closing:
                    now = time.monotonic()
                    due = [o for o, t in self._wanted.items() if t <= now]
                    if due:
                        for object_id in due:
                            del self._wanted[object_id]
                        break
                    wait = min(self._wanted.values(), default=now + 1.0) - now
                    self._cond.wait(max(0.001, wait))
                if self._closing:
                    return
            for object_id in due:
                try:
                    self._fill(object_id)
                except Exception:
                    log.exception("backfill of %s failed", object_id)

    def _fill(self, object_id: str) -> None:
        """Ask the object's ring for what is missing, store it, count what it no longer holds."""
        session = self._session
        assert session is not None
        with self.gaps.lock:
            since = self.gaps.get(object_id).backfill_since()
        self.requests += 1
        selector = f"{self.keys.object_state(object_id)}?since={since};kind=all"
        rows: list[Row] = []
        ring_last: int | None = None
        arrival = time.time()
        for reply in session.get(selector, timeout=self.timeout_s):
            if reply.ok is None:
                error = reply.err.payload.to_bytes() if reply.err is not None else b""
                log.info("backfill of %s: the agent answered an error: %s", object_id, error)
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
        with self.gaps.lock:
            for row in rows:
                self.gaps.see(object_id, row.seq)
            gaps = self.gaps.get(object_id)
            gaps.fresh = False
            before = [(lo, hi) for lo, hi in gaps.missing]
            if ring_last is not None:
                gaps.give_up(ring_last)
            after = [(lo, hi) for lo, hi in gaps.missing]
        self.store.submit(rows)
        self.backfilled += len(rows)
        self._count_unrecovered(object_id, before, after)
        if rows:
            log.info("backfill of %s since %d: %d messages", object_id, since, len(rows))

    def _count_unrecovered(self, object_id: str, before: list[tuple[int, int]], after: list[tuple[int, int]]) -> None:
        """Numbers a backfill could not recover: small ranges are lost messages, huge ones restarts.

        An object agent numbers from its start time in milliseconds, so its restart
        shows as a jump of at least the downtime in ms; a range wider than
        :data:`RESTART_JUMP` is counted in ``restarts``, not in ``lost``.
        """
        kept = set(after)
        for lo, hi in before:
            if (lo, hi) in kept:
                continue
            still = [span for span in after if lo <= span[0] and span[1] <= hi]
            unrecovered = (hi - lo + 1) - sum(h - lo_ + 1 for lo_, h in still)
            if unrecovered <= 0:
                continue
            if hi - lo + 1 > RESTART_JUMP:
                self.restarts += 1
                log.info("%s: its sequence jumped by %d (its agent restarted)", object_id, hi - lo + 1)
            else:
                self.lost += unrecovered
                log.warning("backfill of %s: %d sequence numbers are no longer in its ring", object_id, unrecovered)
