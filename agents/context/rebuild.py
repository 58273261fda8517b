"""Rebuilding the state from the live agents, instead of waiting for the next move.

The liveliness tokens say who is there; one ``objects/*/state`` get returns each
object agent's latest pose and recent events, one ``floor/*/state`` get each
floor's occupancy. Everything is gathered first (:func:`gather`) and applied in
one step (:func:`restore`), so the agent can apply it under its lock and a query
sees the state either before or after the rebuild, never half of it.

With an :class:`~roomsense.protocol.validation.Admission`, the tokens found are
the admission's too, and a state reply counts only as a replayed message does: an
object with a live token, the reply from the session whose messages it holds, each
message valid. The session that answered for a live, unbound object is bound to it,
so the object's next sample from that session counts at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import msgspec
import zenoh

from roomsense.agents.runtime import GarbageCounter
from roomsense.protocol.errors import KeyExprError
from roomsense.protocol.keys import Keys
from roomsense.protocol.messages import ObjectEntering, ObjectEvent, ObjectLeaving, Occupancy, Pose
from roomsense.protocol.validation import Admission

from .state import ContextState

TOKEN_KINDS = ("object", "terminal")
"""The agents whose liveliness tokens the context follows: the things that stand in the room."""


class StateSnapshot(msgspec.Struct, forbid_unknown_fields=False):
    """The part of an object agent's state reply used for a rebuild."""

    object: str
    pose: Pose | None = None
    messages: list[Pose | ObjectEvent] = []
    replier: str = ""
    """The Zenoh id of the session that answered (not part of the reply: set by :func:`gather`)."""


class FloorSnapshot(msgspec.Struct, forbid_unknown_fields=False):
    """The part of a floor agent's ``floor/<id>/state`` reply used for a rebuild."""

    floor: str
    occupancy: Occupancy | None = None


_snapshot = msgspec.json.Decoder(StateSnapshot)
_floor_snapshot = msgspec.json.Decoder(FloorSnapshot)


@dataclass
class LiveRoom:
    """What the live agents answered."""

    tokens: list[tuple[str, str]] = field(default_factory=list)
    """(agent kind, token key) of every live object and terminal."""
    objects: list[StateSnapshot] = field(default_factory=list)
    floors: list[Occupancy] = field(default_factory=list)


def gather(session: zenoh.Session, keys: Keys, timeout_s: float, garbage: GarbageCounter) -> LiveRoom:
    """Ask the live agents for their tokens and states; an undecodable reply is counted and skipped."""
    room = LiveRoom()
    for kind in TOKEN_KINDS:
        for reply in session.liveliness().get(keys.agent(kind, "*"), timeout=timeout_s):
            if reply.ok is not None:
                room.tokens.append((kind, str(reply.ok.key_expr)))
    replies = session.get(keys.object_state("*"), timeout=timeout_s, consolidation=zenoh.ConsolidationMode.NONE)
    for reply in replies:
        if reply.ok is None:
            continue
        try:
            snapshot = _snapshot.decode(reply.ok.payload.to_bytes())
        except (msgspec.DecodeError, msgspec.ValidationError) as exc:
            garbage.count(str(reply.ok.key_expr), "undecodable state reply", str(exc))
            continue
        replier = reply.replier_id
        if replier is not None:
            snapshot.replier = str(replier.zid)
        room.objects.append(snapshot)
    for reply in session.get(keys.floor("*", "state"), timeout=timeout_s):
        if reply.ok is None:
            continue
        try:
            floor = _floor_snapshot.decode(reply.ok.payload.to_bytes())
        except (msgspec.DecodeError, msgspec.ValidationError) as exc:
            garbage.count(str(reply.ok.key_expr), "undecodable floor state", str(exc))
            continue
        if floor.occupancy is not None:
            room.floors.append(floor.occupancy)
    return room


def restore(
    state: ContextState,
    room: LiveRoom,
    keys: Keys,
    garbage: GarbageCounter,
    admission: Admission | None = None,
    now: float = 0.0,
) -> int:
    """Apply what the live agents answered, silently; returns how many objects got a pose back.

    The derived events this makes are dropped and :attr:`ContextState.changed` is cleared:
    events are published only for changes after the rebuild. ``now`` is the receiver's clock
    for the admission's checks.
    """
    for occupancy in room.floors:
        state.apply_occupancy(occupancy)
    for kind, key in room.tokens:
        try:
            object_id = keys.parse_agent_key(key)[1]
        except KeyExprError as exc:
            garbage.count(key, "bad token key", str(exc))
            continue
        state.set_token(object_id, True, kind=kind)
        if admission is not None:
            released = admission.token(kind, object_id, True, now)
            for message, arrival in released.accepted:
                if isinstance(message, Pose):
                    state.update_pose(message, arrival)
                else:
                    state.apply_object_event(message, arrival)
            for refused_key, refused in released.refused:
                garbage.count(refused_key, refused.reason, str(refused))
    restored: set[str] = set()
    this_room = keys.prefix.split("/", 1)[1]
    for snapshot in room.objects:
        key = _state_key(keys, snapshot.object)
        if admission is not None and not _admitted(snapshot, admission, key, garbage, now):
            continue
        after = -1
        if snapshot.pose is not None:
            if snapshot.pose.room in ("", this_room):  # not a pose of the room it came from, before its first here
                state.update_pose(snapshot.pose)
            after = snapshot.pose.seq
        for message in snapshot.messages:
            # A handover's messages are for the contexts that saw it live; the token says where the object is now.
            if not isinstance(message, Pose | ObjectLeaving | ObjectEntering) and message.seq > after:
                state.apply_object_event(message)
        if snapshot.object in state and state.tracked(snapshot.object).pose is not None:
            restored.add(snapshot.object)
    state.evaluate_facing()
    state.changed.clear()
    return len(restored)


def _state_key(keys: Keys, object_id: str) -> str:
    """The key a state reply counts under (an id that is no key chunk is counted under the wildcard)."""
    try:
        return keys.object_state(object_id)
    except KeyExprError:
        return keys.object_state("*")


def _admitted(snapshot: StateSnapshot, admission: Admission, key: str, garbage: GarbageCounter, now: float) -> bool:
    """Whether a state reply counts; its refused messages are dropped from it (and counted)."""
    kept = admission.state_reply(
        snapshot.object,
        snapshot.pose,
        snapshot.messages,
        now,
        replier=snapshot.replier,
        refused=lambda refusal: garbage.count(key, refusal.reason, str(refusal)),
    )
    if kept is None:
        return False
    snapshot.messages = kept
    return True
