"""What comes in: samples of the object and floor streams and liveliness changes, admitted onto the state.

Object keys are ``<prefix>/objects/<id>/pose|events`` (a message that names
another object than its key is garbage); floor keys are
``<prefix>/floor/<id>/events|occupancy``; a token change is a
:class:`TokenChange` on ``<prefix>/agents/<kind>/<id>``. Every sample goes through
the agent's :class:`~roomsense.protocol.validation.Admission` before it counts: a
sample that is too large, cannot be decoded or breaks a check is counted per
reason and key by the :class:`~roomsense.agents.runtime.GarbageCounter` and
skipped; one whose object's token is not known yet is held until the token comes
(then applied) or for a few seconds (then refused). Without an admission (a
benchmark's comparison) samples are taken as they come.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any, NamedTuple

from roomsense.agents.runtime import GarbageCounter, Item, decode_object_message
from roomsense.protocol import codec
from roomsense.protocol.errors import DecodeError, KeyExprError
from roomsense.protocol.keys import Keys
from roomsense.protocol.messages import FloorEvent, ObjectEvent, Occupancy, Pose
from roomsense.protocol.validation import Admission, Released, SampleRefused

from .state import ContextState

log = logging.getLogger(__name__)

_JSON_POSE = f"{codec.MIME['json']};{codec.SCHEMA_PREFIX}pose"
"""``application/json;roomsense/pose``: the encoding of the samples that are most of the traffic."""


class TokenChange(NamedTuple):
    """A liveliness token appeared (``alive``) or went, queued in order with the samples."""

    key: str
    alive: bool


class Intake:
    """Applies a batch of :class:`~roomsense.agents.runtime.Item` and :class:`TokenChange` to the state."""

    def __init__(
        self,
        state: ContextState,
        keys: Keys,
        garbage: GarbageCounter,
        admission: Admission | None = None,
        *,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self._state = state
        self._keys = keys
        self._garbage = garbage
        self.admission = admission
        self._clock = clock

    def apply(self, items: list[Item | TokenChange], events: list[Any]) -> None:
        """Apply ``items`` in order, appending the derived events they cause to ``events``.

        A JSON pose, the bulk, is handled in the loop itself; everything else by :meth:`_apply_one`.
        """
        admission = self.admission
        if admission is None:
            self._apply_unchecked(items, events)
            return
        now = self._clock()
        object_stream = self._keys.object_stream
        update_pose = self._state.update_pose
        admit = admission.live_pose
        extend = events.extend
        apply_one = self._apply_one
        count = self._garbage.count
        for item in items:
            try:
                if type(item) is not TokenChange and item.encoding.startswith(_JSON_POSE):
                    stream = object_stream(item.key)
                    if stream is not None and stream[1] == "pose":
                        arrival = item.arrival
                        pose = admit(stream[0], item.payload, Pose, "json", item.hlc, now, item.key, arrival)
                        if pose is not None:
                            extend(update_pose(pose, arrival))
                        continue
                apply_one(item, events, now)
            except SampleRefused as exc:
                count(item.key, exc.reason, str(exc))
            except (DecodeError, KeyExprError) as exc:
                count(item.key, "undecodable payload", str(exc))
        self._notices(admission)

    def _apply_one(self, item: Item | TokenChange, events: list[Any], now: float) -> None:
        state = self._state
        admission = self.admission
        if isinstance(item, TokenChange):
            kind, object_id = self._keys.parse_agent_key(item.key)
            events.extend(state.set_token(object_id, item.alive, kind=kind))
            if admission is not None:
                self._released(admission.token(kind, object_id, item.alive, now), events)
            return
        key = item.key
        decode = _decode if admission is None else admission.validator.decode
        fmt = codec.format_of(item.encoding)
        stream = self._keys.object_stream(key)
        if stream is not None:
            object_id, name = stream
            if name == "pose":
                if admission is None:
                    pose = decode(item.payload, Pose, fmt, object_id=object_id, noun="pose")
                else:
                    pose = admission.live_pose(
                        object_id, item.payload, Pose, fmt, item.hlc, now, key=key, item=item.arrival
                    )
                if pose is not None:
                    events.extend(state.update_pose(pose, item.arrival))
                return
            if name == "events":
                event = decode(item.payload, ObjectEvent, fmt, object_id=object_id, noun="event")
                if admission is None or admission.event(object_id, event, item.hlc, now, key=key, item=item.arrival):
                    events.extend(state.apply_object_event(event, item.arrival))
                return
        else:
            match self._keys.relative(key):
                case ["floor", _, "events"]:
                    floor_event = decode(item.payload, FloorEvent, fmt)
                    if admission is not None:
                        admission.stream_event(floor_event, item.hlc, now)
                    state.apply_floor_event(floor_event)
                    return
                case ["floor", _, "occupancy"]:
                    occupancy = decode(item.payload, Occupancy, fmt)
                    if admission is not None:
                        admission.validator.check_timing(occupancy.seq, occupancy.time, now, None)
                    state.apply_occupancy(occupancy)
                    return
        self._garbage.count(key, "unexpected key")

    def _released(self, released: Released, events: list[Any]) -> None:
        """Apply the held samples a token let in; count those it refused."""
        state = self._state
        for message, arrival in released.accepted:
            if isinstance(message, Pose):
                events.extend(state.update_pose(message, arrival))
            else:
                events.extend(state.apply_object_event(message, arrival))
        for key, refused in released.refused:
            self._garbage.count(key, refused.reason, str(refused))

    def tick(self) -> None:
        """Held samples whose token did not come in time are refused; conflicts are logged."""
        admission = self.admission
        if admission is None:
            return
        if admission.held:
            for key, refused in admission.expire(self._clock()):
                self._garbage.count(key, refused.reason, str(refused))
        self._notices(admission)

    @staticmethod
    def _notices(admission: Admission) -> None:
        for notice in admission.sources.take_notices():
            log.error("context: %s", notice)

    # ---------------------------------------------------------------- without validation

    def _apply_unchecked(self, items: list[Item | TokenChange], events: list[Any]) -> None:
        object_stream = self._keys.object_stream
        update_pose = self._state.update_pose
        extend = events.extend
        now = self._clock()
        for item in items:
            try:
                if type(item) is not TokenChange and item.encoding.startswith(_JSON_POSE):
                    stream = object_stream(item.key)
                    if stream is not None and stream[1] == "pose":
                        pose = decode_object_message(item.payload, Pose, "json", stream[0], "pose")
                        extend(update_pose(pose, item.arrival))
                        continue
                self._apply_one(item, events, now)
            except (DecodeError, KeyExprError) as exc:
                self._garbage.count(item.key, "undecodable payload", str(exc))


def _decode(payload: bytes, kind: Any, fmt: codec.Format, *, object_id: str | None = None, noun: str = "") -> Any:
    """Decoding without the validation's checks (an intake without an admission)."""
    if object_id is None:
        return codec.decode(payload, kind, fmt)
    return decode_object_message(payload, kind, fmt, object_id, noun)
