"""What comes in from every room: object poses and events, the rooms' context events, object tokens.

Keys are ``<site>/<room>/objects/<id>/pose|events``, ``<site>/<room>/context/events`` and, for token
changes (:class:`TokenChange`), ``<site>/<room>/agents/object|terminal/<id>``. The room chunk must be one
of the building's rooms; the building's own keys (``<site>/building/…``, which the site-wide subscriptions
match too) are skipped, anything else is counted as an unexpected key. Every sample goes through the
agent's :class:`~roomsense.protocol.validation.Admission`, as in a room's context agent: refused samples
are counted per reason and key, samples whose object's token is not known yet are held for it.

The admission knows an object's tokens per room (``object in <room>``): while an object hands over, its
token under the new room may appear before or after the old one goes, and the same source speaks for
it throughout.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import msgspec

from roomsense.agents.runtime import GarbageCounter, Item
from roomsense.protocol import codec
from roomsense.protocol.building import BUILDING_ROOM
from roomsense.protocol.errors import DecodeError, KeyExprError
from roomsense.protocol.messages import Hlc, Id, Name, ObjectEvent, Pose, Seq, Time
from roomsense.protocol.validation import Admission, Released, SampleRefused

from .state import BuildingState

log = logging.getLogger(__name__)

TOKEN_KINDS = ("object", "terminal")


class TokenChange(NamedTuple):
    """A liveliness token appeared (``alive``) or went, queued in order with the samples."""

    key: str
    alive: bool


class RoomEvent(msgspec.Struct, frozen=True, forbid_unknown_fields=False):
    """What the building reads of a room's context event: its type and the fields every event has.

    Read this way, an event type added to a room's context later is counted, not refused.
    """

    type: Name
    object: Id
    seq: Seq
    time: Time
    hlc: Hlc = ""


class Intake:
    """Applies a batch of :class:`~roomsense.agents.runtime.Item` and :class:`TokenChange` to the state."""

    def __init__(
        self,
        state: BuildingState,
        site: str,
        garbage: GarbageCounter,
        admission: Admission,
        *,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self._state = state
        self._site = site
        self._garbage = garbage
        self.admission = admission
        self._clock = clock
        self.room_events: dict[str, dict[str, int]] = {}
        """Context events of each room by type (what the rooms' context agents said)."""

    def _room_of(self, parts: list[str], key: str) -> str | None:
        if len(parts) > 1 and parts[1] == BUILDING_ROOM and parts[0] == self._site:
            return None  # the building's own keys (its events match <site>/*/context/events): not a room's
        if len(parts) < 4 or parts[0] != self._site or not self._state.knows_room(parts[1]):
            self._garbage.count(key, "unexpected key", f"{key!r} is not under a room of the building")
            return None
        return parts[1]

    def apply(self, items: list[Item | TokenChange], events: list[Any]) -> None:
        """Apply ``items`` in order, appending the building events they cause to ``events``."""
        now = self._clock()
        count = self._garbage.count
        for item in items:
            try:
                if isinstance(item, TokenChange):
                    self._token(item, events, now)
                else:
                    self._sample(item, events, now)
            except SampleRefused as exc:
                count(item.key, exc.reason, str(exc))
            except (DecodeError, KeyExprError) as exc:
                count(item.key, "undecodable payload", str(exc))
        self._notices()

    def _token(self, change: TokenChange, events: list[Any], now: float) -> None:
        parts = change.key.split("/")
        room = self._room_of(parts, change.key)
        if room is None:
            return
        if len(parts) != 5 or parts[2] != "agents" or parts[3] not in TOKEN_KINDS or not parts[4]:
            self._garbage.count(change.key, "unexpected key", f"{change.key!r} is no object or terminal token")
            return
        kind, object_id = parts[3], parts[4]
        events.extend(self._state.token(room, object_id, change.alive, now, kind=kind))
        self._released(self.admission.token(f"{kind} in {room}", object_id, change.alive, now), events)

    def _sample(self, item: Item, events: list[Any], now: float) -> None:
        key = item.key
        parts = key.split("/")
        room = self._room_of(parts, key)
        if room is None:
            return
        admission = self.admission
        fmt = codec.format_of(item.encoding)
        if len(parts) == 5 and parts[2] == "objects" and parts[3]:
            object_id = parts[3]
            if parts[4] == "pose":
                pose = admission.live_pose(object_id, item.payload, Pose, fmt, item.hlc, now, key, item)
                if pose is not None:
                    events.extend(self._state.update_pose(room, pose, item.arrival))
                return
            if parts[4] == "events":
                decode = admission.validator.decode
                event = decode(item.payload, ObjectEvent, fmt, object_id=object_id, noun="event")
                if admission.event(object_id, event, item.hlc, now, key=key, item=item):
                    self._state.apply_object_event(room, event)
                return
        elif len(parts) == 4 and parts[2] == "context" and parts[3] == "events":
            room_event = admission.validator.decode(item.payload, RoomEvent, fmt)
            admission.stream_event(room_event, item.hlc, now)
            by_type = self.room_events.setdefault(room, {})
            by_type[room_event.type] = by_type.get(room_event.type, 0) + 1
            return
        self._garbage.count(key, "unexpected key")

    def _released(self, released: Released, events: list[Any]) -> None:
        """Apply the held samples a token let in; count those it refused."""
        state = self._state
        for message, item in released.accepted:
            room = item.key.split("/")[1]
            if isinstance(message, Pose):
                events.extend(state.update_pose(room, message, item.arrival))
            else:
                state.apply_object_event(room, message)
        for key, refused in released.refused:
            self._garbage.count(key, refused.reason, str(refused))

    def tick(self) -> None:
        """Objects gone past the exit delay are lost; held samples whose token did not come in time are refused."""
        now = self._clock()
        self._state.expire(now)
        admission = self.admission
        if admission.held:
            for key, refused in admission.expire(now):
                self._garbage.count(key, refused.reason, str(refused))
        self._notices()

    def _notices(self) -> None:
        for notice in self.admission.sources.take_notices():
            log.error("building: %s", notice)
