"""The building's view rebuilt from the live agents at start, as a room's context agent rebuilds its room.

One liveliness get on ``<site>/*/agents/object/*`` (and ``terminal``) says which objects live and in which
room; one ``<site>/*/objects/*/state`` get returns each object agent's latest pose. A state reply counts as
a replayed message does: the object's token lives, each message is valid and was published by the session
that answered, which is then bound to the object. A snapshot's pose is placed in the room it names
(:attr:`~roomsense.protocol.messages.Pose.room`) when that is a room of the building, else in the room of
the reply's key. Everything is gathered first, then applied in one step under the agent's lock, silently.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import msgspec
import zenoh

from roomsense.agents.runtime import GarbageCounter
from roomsense.protocol.keys import Keys
from roomsense.protocol.messages import ObjectEvent, Pose
from roomsense.protocol.validation import Admission

from .intake import TOKEN_KINDS
from .state import BuildingState


class Snapshot(msgspec.Struct, forbid_unknown_fields=False):
    """The part of an object agent's state reply the building uses."""

    object: str
    pose: Pose | None = None
    messages: list[Pose | ObjectEvent] = []
    key: str = ""
    """The reply's key (set by :func:`gather`)."""
    room: str = ""
    """The room of the reply's key (set by :func:`gather`)."""
    replier: str = ""
    """The Zenoh id of the session that answered (set by :func:`gather`)."""


_snapshot = msgspec.json.Decoder(Snapshot)


@dataclass
class LiveBuilding:
    tokens: list[str] = field(default_factory=list)
    """The keys of every live object and terminal token."""
    objects: list[Snapshot] = field(default_factory=list)


def gather(session: zenoh.Session, keys: Keys, timeout_s: float, garbage: GarbageCounter) -> LiveBuilding:
    """Ask every room's live agents for their tokens and states (``keys`` are site-wide)."""
    found = LiveBuilding()
    for kind in TOKEN_KINDS:
        for reply in session.liveliness().get(keys.agent(kind, "*"), timeout=timeout_s):
            if reply.ok is not None:
                found.tokens.append(str(reply.ok.key_expr))
    replies = session.get(keys.object_state("*"), timeout=timeout_s, consolidation=zenoh.ConsolidationMode.NONE)
    for reply in replies:
        if reply.ok is None:
            continue
        key = str(reply.ok.key_expr)
        try:
            snapshot = _snapshot.decode(reply.ok.payload.to_bytes())
        except (msgspec.DecodeError, msgspec.ValidationError) as exc:
            garbage.count(key, "undecodable state reply", str(exc))
            continue
        snapshot.key = key
        snapshot.room = keys.room_of(key) or ""
        replier = reply.replier_id
        if replier is not None:
            snapshot.replier = str(replier.zid)
        found.objects.append(snapshot)
    return found


def restore(
    state: BuildingState, found: LiveBuilding, garbage: GarbageCounter, admission: Admission, now: float
) -> int:
    """Apply what the live agents answered; returns how many objects got a pose. Events it makes are dropped."""
    for key in found.tokens:
        parts = key.split("/")
        if len(parts) != 5 or not state.knows_room(parts[1]) or parts[3] not in TOKEN_KINDS:
            garbage.count(key, "unexpected key", f"{key!r} is no object token of a room of the building")
            continue
        room, kind, object_id = parts[1], parts[3], parts[4]
        state.token(room, object_id, True, now, kind=kind)
        released = admission.token(f"{kind} in {room}", object_id, True, now)
        for message, item in released.accepted:
            held_room = item.key.split("/")[1]
            if isinstance(message, Pose):
                state.update_pose(held_room, message, item.arrival)
            else:
                state.apply_object_event(held_room, message)
        for refused_key, refused in released.refused:
            garbage.count(refused_key, refused.reason, str(refused))
    posed: set[str] = set()
    for snapshot in found.objects:
        if not _admitted(snapshot, admission, garbage, now):
            continue
        pose = snapshot.pose
        if pose is not None:
            room = pose.room if state.knows_room(pose.room) else snapshot.room
            if state.knows_room(room):
                state.update_pose(room, pose)
                posed.add(snapshot.object)
        after = -1 if pose is None else pose.seq
        for message in snapshot.messages:
            if not isinstance(message, Pose) and message.seq > after and state.knows_room(snapshot.room):
                state.apply_object_event(snapshot.room, message)
    state.changed.clear()
    return len(posed)


def _admitted(snapshot: Snapshot, admission: Admission, garbage: GarbageCounter, now: float) -> bool:
    """Whether a state reply counts; its refused messages are dropped from it (and counted)."""
    kept = admission.state_reply(
        snapshot.object,
        snapshot.pose,
        snapshot.messages,
        now,
        replier=snapshot.replier,
        refused=lambda refusal: garbage.count(snapshot.key, refusal.reason, str(refusal)),
    )
    if kept is None:
        return False
    snapshot.messages = kept
    return True
