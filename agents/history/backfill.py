"""Gap repair: asking object agents' rings for the numbers the store missed, on a thread of its own.

A gap (a jump in an object's numbers), a first sight of an object, an object
agent's liveliness token appearing, rows a full spool had to drop and a new
database all ask for a backfill; shortly after (``delay_s``, so a burst of asks
makes one query) the thread queries ``objects/<id>/state?since=<n>;kind=all`` and
stores the replies like live samples. While the database refuses writes the
backfill waits (what it fetched would only fill the spool).

What the ring no longer holds is told apart truthfully. The reply says where the
agent's numbering began this run (``seq_base``): the numbers between the last one
the store has of an earlier run and that base were never published — a restart,
counted in ``restarts``. Numbers published (within a run) that no ring holds any
more are ``lost``. A reply without ``seq_base`` (an agent older than the field)
falls back on the jump's width: one wider than :data:`RESTART_JUMP` is taken for
a restart.

A building's stores ask site-wide (``<site>/*/objects/<id>/state``): an object that moved
answers from the room it is in now, with the messages it published in every room. Each
message is stored with the room it names (a pose's ``room``, an event's pose's), else the
room of the message before it, else the room that answered (see :func:`_rooms_of`); a message of a room the store
does not keep is another store's, so its number counts as seen, not missing.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import msgspec
import zenoh

from roomsense.agents.runtime import AgentError, GarbageCounter
from roomsense.protocol import codec
from roomsense.protocol.errors import KeyExprError
from roomsense.protocol.messages import ObjectEvent, Pose

from .gaps import GapTracker
from .records import Row, event_row, message_room, pose_row
from .scope import HistoryScope
from .store import HistoryStore

log = logging.getLogger(__name__)

RESTART_JUMP = 10_000
"""For a state reply without ``seq_base`` only: a wider jump is taken for the agent's restart."""
DEFER_S = 1.0
"""How long a backfill waits before it looks again whether the database takes writes."""

MessageCheck = Callable[[str, Pose | ObjectEvent, str | None], str | None]
"""``check(object id, message, replier's Zenoh id)``: the reason a message of a state reply is refused (its seq,
time, place, or a publisher that is not the object's agent), ``None`` when it is taken."""


class StateReply(msgspec.Struct, forbid_unknown_fields=False):
    """The part of an object agent's state reply the store needs."""

    object: str
    messages: list[Pose | ObjectEvent] = []
    seq: int | None = None
    seq_base: int | None = None
    """The agent's numbering this run starts above it (its first message is ``seq_base + 1``)."""


_state_reply = msgspec.json.Decoder(StateReply)


class Backfiller:
    """Fills the gaps of :class:`~.gaps.GapTracker` from the object agents' rings."""

    def __init__(
        self,
        scope: HistoryScope,
        gaps: GapTracker,
        store: HistoryStore,
        garbage: GarbageCounter,
        *,
        enabled: bool = True,
        delay_s: float = 0.2,
        timeout_s: float = 3.0,
        check: MessageCheck | None = None,
    ) -> None:
        self.scope = scope
        self.keys = scope.keys
        self.gaps = gaps
        self.store = store
        self.garbage = garbage
        self.enabled = enabled
        self.delay_s = delay_s
        self.timeout_s = timeout_s
        self.check = check
        """Validates each message of a reply (seq, time, bounds, its source); ``None`` takes them all."""
        self.requests = 0
        """State queries sent."""
        self.backfilled = 0
        """Messages the replies held (stored, or counted as duplicates when the store had them)."""
        self.refused = 0
        """Messages of replies the check refused."""
        self.lost = 0
        """Numbers an object agent published (within one run) that no ring held any more."""
        self.restarts = 0
        """Restarts of object agents: jumps from an earlier run's last stored number to a new run's base."""
        self._session: zenoh.Session | None = None
        self._wanted: dict[str, float] = {}
        self._cond = threading.Condition()
        self._closing = False
        self._thread: threading.Thread | None = None

    def start(self, session: zenoh.Session) -> None:
        """Start the thread (nothing when backfill is off)."""
        self._session = session
        if not self.enabled:
            return
        with self._cond:
            self._closing = False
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

    def request_missing(self) -> list[str]:
        """Backfill every object with missing numbers (after the database takes writes again); returns their ids."""
        with self.gaps.lock:
            ids = self.gaps.with_missing()
        for object_id in ids:
            self.request(object_id, delay_s=0.0)
        return ids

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
        ids = list(dict.fromkeys(ids))  # an object handed over between rooms may hold two tokens a moment
        for object_id in ids:
            self.request(object_id, delay_s=0.0)
        return ids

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
                if not self.store.writable:
                    self.request(object_id, delay_s=DEFER_S)
                    continue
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
        elsewhere: list[int] = []
        """Numbers of messages published in rooms another store keeps."""
        ring_last: int | None = None
        seq_base: int | None = None
        answered = False
        arrival = time.time()
        keeps = self.scope.keeps
        for reply in session.get(selector, timeout=self.timeout_s):
            if reply.ok is None:
                error = reply.err.payload.to_bytes() if reply.err is not None else b""
                log.info("backfill of %s: the agent answered an error: %s", object_id, error)
                continue
            key = str(reply.ok.key_expr)
            try:
                state = _state_reply.decode(reply.ok.payload.to_bytes())
            except (msgspec.DecodeError, msgspec.ValidationError) as exc:
                self.garbage.count(key, "undecodable state reply", str(exc))
                continue
            replier = None if reply.replier_id is None else str(reply.replier_id)
            accepted = self._accepted(object_id, key, state, replier)
            if accepted is None:
                continue
            answered = True
            ring_last, seq_base = state.seq, state.seq_base
            answered_from = self.keys.room_of(key) or ""
            for message, room in zip(accepted, _rooms_of(accepted, answered_from), strict=True):
                if not keeps(room):
                    elsewhere.append(message.seq)
                    continue
                payload = codec.encode(message)
                if isinstance(message, Pose):
                    rows.append(pose_row(message, payload, arrival, room))
                else:
                    rows.append(event_row("object", object_id, message, payload, arrival, room))
        if not answered:
            return
        with self.gaps.lock:
            for row in rows:
                self.gaps.see(object_id, row.seq)
            for seq in elsewhere:
                self.gaps.see(object_id, seq)
            gaps = self.gaps.get(object_id)
            gaps.fresh = False
            before = [(lo, hi) for lo, hi in gaps.missing]
            jumped = gaps.restart_at(seq_base) if seq_base is not None else 0
            lost = gaps.give_up(ring_last) if ring_last is not None else 0
            after = [(lo, hi) for lo, hi in gaps.missing]
        self.store.submit(rows)
        self.backfilled += len(rows)
        if seq_base is None:
            self._count_by_width(object_id, before, after)
        else:
            self._count(object_id, seq_base, jumped, lost)
        if rows:
            log.info("backfill of %s since %d: %d messages", object_id, since, len(rows))

    def _accepted(
        self, object_id: str, key: str, state: StateReply, replier: str | None
    ) -> list[Pose | ObjectEvent] | None:
        """The messages of ``state`` the store takes; ``None`` when the whole reply is refused."""
        if state.object != object_id:
            self.garbage.count(key, "state reply names another object", state.object)
            return None
        accepted: list[Pose | ObjectEvent] = []
        for message in state.messages:
            if message.object != object_id:
                self.garbage.count(key, "state reply names another object", message.object)
                continue
            reason = None if self.check is None else self.check(object_id, message, replier)
            if reason is not None:
                self.refused += 1
                self.garbage.count(key, reason, f"seq {message.seq} of a state reply answered by {replier}")
                continue
            accepted.append(message)
        if state.messages and not accepted:
            return None  # nothing of it is believable: neither are its seq and seq_base
        return accepted

    def _count(self, object_id: str, seq_base: int, jumped: int, lost: int) -> None:
        if jumped:
            self.restarts += 1
            log.info(
                "%s: its agent restarted (numbers up to %d were never published; the new run counts on from %d)",
                object_id,
                seq_base,
                seq_base + 1,
            )
        if lost:
            self.lost += lost
            log.warning(
                "backfill of %s: %d sequence numbers its agent published are no longer in its ring (lost)",
                object_id,
                lost,
            )

    def _count_by_width(self, object_id: str, before: list[tuple[int, int]], after: list[tuple[int, int]]) -> None:
        """Without ``seq_base``: a wide unrecovered range is taken for a restart, a narrow one for lost messages."""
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


def _rooms_of(messages: list[Pose | ObjectEvent], answered_from: str) -> list[str]:
    """The room of each message of a ring: its own (:func:`~.records.message_room`), else the one of the message
    before it (an ``object-leaving``'s ``to_room`` for the messages after it; for the first ones: of the first
    that names one), else the room whose key answered."""
    rooms: list[str] = []
    last = ""
    for message in messages:
        named = message_room(message)
        rooms.append(named or last)
        last = named or last
        to_room = getattr(message, "to_room", None)
        if isinstance(to_room, str) and to_room:
            last = to_room  # the agent speaks under the new room's prefix after it
    fallback = next((room for room in rooms if room), answered_from)
    return [room or fallback for room in rooms]
