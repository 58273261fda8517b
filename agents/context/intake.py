"""What comes in: samples of the object and floor streams and liveliness changes, decoded onto the state.

Object keys are ``<prefix>/objects/<id>/pose|events`` (a message that names
another object than its key is garbage); floor keys are
``<prefix>/floor/<id>/events|occupancy``; a token change is a
:class:`TokenChange` on ``<prefix>/agents/<kind>/<id>``. Anything that cannot be
decoded is counted by the :class:`~roomsense.agents.runtime.GarbageCounter` and
skipped.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from roomsense.agents.runtime import GarbageCounter, Item, decode_object_message
from roomsense.protocol import codec
from roomsense.protocol.errors import DecodeError, KeyExprError
from roomsense.protocol.keys import Keys
from roomsense.protocol.messages import FloorEvent, ObjectEvent, Occupancy, Pose

from .state import ContextState

_JSON_POSE = f"{codec.MIME['json']};{codec.SCHEMA_PREFIX}pose"
"""``application/json;roomsense/pose``: the encoding of the samples that are most of the traffic."""


class TokenChange(NamedTuple):
    """A liveliness token appeared (``alive``) or went, queued in order with the samples."""

    key: str
    alive: bool


class Intake:
    """Applies a batch of :class:`~roomsense.agents.runtime.Item` and :class:`TokenChange` to the state."""

    def __init__(self, state: ContextState, keys: Keys, garbage: GarbageCounter) -> None:
        self._state = state
        self._keys = keys
        self._garbage = garbage

    def apply(self, items: list[Item | TokenChange], events: list[Any]) -> None:
        """Apply ``items`` in order, appending the derived events they cause to ``events``.

        A JSON pose, the bulk, is handled in the loop itself; everything else by :meth:`_apply_one`.
        """
        object_stream = self._keys.object_stream
        update_pose = self._state.update_pose
        extend = events.extend
        apply_one = self._apply_one
        for item in items:
            try:
                if type(item) is not TokenChange and item.encoding.startswith(_JSON_POSE):
                    stream = object_stream(item.key)
                    if stream is not None and stream[1] == "pose":
                        pose = decode_object_message(item.payload, Pose, "json", stream[0], "pose")
                        extend(update_pose(pose, item.arrival))
                        continue
                apply_one(item, events)
            except (DecodeError, KeyExprError) as exc:
                self._garbage.count(item.key, "undecodable payload", str(exc))

    def _apply_one(self, item: Item | TokenChange, events: list[Any]) -> None:
        state = self._state
        if isinstance(item, TokenChange):
            kind, object_id = self._keys.parse_agent_key(item.key)
            events.extend(state.set_token(object_id, item.alive, kind=kind))
            return
        key = item.key
        stream = self._keys.object_stream(key)
        if stream is not None:
            object_id, name = stream
            if name == "pose":
                fmt = codec.format_of(item.encoding)
                pose = decode_object_message(item.payload, Pose, fmt, object_id, "pose")
                events.extend(state.update_pose(pose, item.arrival))
                return
            if name == "events":
                fmt = codec.format_of(item.encoding)
                event = decode_object_message(item.payload, ObjectEvent, fmt, object_id, "event")
                events.extend(state.apply_object_event(event, item.arrival))
                return
        else:
            match self._keys.relative(key):
                case ["floor", _, "events"]:
                    state.apply_floor_event(codec.decode(item.payload, FloorEvent, codec.format_of(item.encoding)))
                    return
                case ["floor", _, "occupancy"]:
                    state.apply_occupancy(codec.decode(item.payload, Occupancy, codec.format_of(item.encoding)))
                    return
        self._garbage.count(key, "unexpected key")
