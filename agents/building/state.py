"""Where every object of the building is: its room, with containment hysteresis, and its latest pose.

Rooms are the first level of "where". An object's room is decided from two kinds of evidence, each
under a room's prefix ``<site>/<room>/…``: its agent's liveliness token (``agents/object/<id>`` or
``agents/terminal/<id>``) and its poses (``objects/<id>/pose``). The rule, as RTLS systems keep
containment at doorways:

* the room changes on a **handover** only: the object's latest pose came under room B *and* its token
  lives in B. One without the other changes nothing: a token declared in B before the first pose there
  (an agent that hands over its token first), or a pose under B while the token is still only in A (a
  stray sample), leave the object where it was until the other evidence comes;
* a pose older than the latest one known (by the object's sequence number, one counter across rooms)
  is late: it never moves the object back. So an object whose token is in B stays in B when an old
  pose from A arrives after its first poses in B;
* the first room an object is seen in is taken silently; every later change is an
  :class:`~.events.ObjectChangedRoom` event;
* when its last token goes and no token of it comes back within ``lost_after_s`` (an exit delay: an
  agent that hands over drops its old token before it declares the new one), the object is *lost*
  (``alive`` false): it keeps its last room and pose (queries show where it was last) until a token
  and a pose bring it back.

Pure: no I/O, no threads; the caller serialises access and passes its clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from roomsense.protocol.location.algorithms import ALGORITHMS
from roomsense.protocol.messages import ObjectAppeared, ObjectEvent, ObjectLifted, Pose

from .errors import QueryError
from .events import ObjectChangedRoom

Clock = Callable[[], tuple[float, str]]
"""Returns ``(unix seconds, hlc string)`` for a new event."""


@dataclass(slots=True)
class Whereabouts:
    """What the building knows of one object."""

    id: str
    kind: str = "object"
    tokens: set[str] = field(default_factory=set)
    """The rooms under whose prefix a token of the object lives now (two, briefly, during a handover)."""
    room: str | None = None
    """The room the object is in (its last room while it is lost); ``None`` before any evidence."""
    since: float | None = None
    """When it entered :attr:`room` (the building's clock; the time it was first seen for its first room)."""
    pose: Pose | None = None
    pose_room: str | None = None
    """The room whose prefix :attr:`pose` came under."""
    received: float = 0.0
    ever_alive: bool = False
    gone_since: float | None = None
    """When its last token went, while it may still come back (the exit delay)."""
    lost: bool = False
    lifted: bool = False
    last_event: str = ""
    changes: int = 0
    """Room changes seen since the agent started."""

    @property
    def alive(self) -> bool | None:
        """True while a token lives, False after the last one went, None when none was ever seen."""
        if self.tokens or (self.ever_alive and not self.lost):
            return True
        return False if self.ever_alive else None


class BuildingState:
    """Every object's room and latest pose; room changes become :class:`ObjectChangedRoom` events."""

    def __init__(
        self,
        rooms: Iterable[str],
        *,
        terminals: Iterable[str] = (),
        clock: Clock,
        seq_base: int,
        lost_after_s: float = 2.0,
    ) -> None:
        self.lost_after_s = lost_after_s
        self.rooms: tuple[str, ...] = tuple(rooms)
        self._room_set = frozenset(self.rooms)
        self._terminals = frozenset(terminals)
        self._clock = clock
        self.seq = seq_base
        """The last seq used for an event (starts at the agent's start time in ms)."""
        self.objects: dict[str, Whereabouts] = {}
        self.changed: set[str] = set()
        """Names of what changed since the caller last cleared it: ``pose``, ``room``, ``alive``."""
        self.late_poses = 0
        """Poses older than the latest known of their object (taken for nothing)."""
        self.strays = 0
        """Poses under a room where the object has no token (they moved no object)."""

    def __contains__(self, object_id: object) -> bool:
        return object_id in self.objects

    def __len__(self) -> int:
        return len(self.objects)

    def knows_room(self, room: str) -> bool:
        return room in self._room_set

    def _track(self, object_id: str, kind: str = "object") -> Whereabouts:
        found = self.objects.get(object_id)
        if found is None:
            found = self.objects[object_id] = Whereabouts(
                object_id, "terminal" if object_id in self._terminals else kind
            )
        return found

    # ---------------------------------------------------------------- evidence

    def token(self, room: str, object_id: str, alive: bool, now: float, *, kind: str = "object") -> list[Any]:
        """The object's token under ``room`` appeared (``alive``) or went at ``now``; returns the events it caused."""
        obj = self._track(object_id, kind)
        if kind == "terminal":
            obj.kind = "terminal"
        was = obj.alive
        if alive:
            obj.tokens.add(room)
            obj.ever_alive = True
            obj.gone_since = None
            obj.lost = False
        else:
            obj.tokens.discard(room)
            if not obj.tokens and obj.ever_alive and not obj.lost:
                obj.gone_since = now
        if obj.alive != was:
            self.changed.add("alive")
        return self._settle(obj)

    def expire(self, now: float) -> None:
        """Objects whose last token went more than ``lost_after_s`` ago, and did not come back, are lost."""
        for obj in self.objects.values():
            if obj.gone_since is not None and now - obj.gone_since >= self.lost_after_s:
                obj.gone_since = None
                obj.lost = True
                self.changed.add("alive")

    def update_pose(self, room: str, pose: Pose, arrival: float = 0.0) -> list[Any]:
        """A pose of the object under ``room``'s prefix (already admitted); returns the events it caused."""
        obj = self._track(pose.object)
        last = obj.pose
        if last is not None and pose.seq <= last.seq:
            self.late_poses += 1
            return []
        if pose.estimator in ALGORITHMS:
            obj.kind = "terminal"
        obj.pose = pose
        obj.pose_room = room
        obj.received = arrival or time.time()
        obj.lifted = False
        self.changed.add("pose")
        if room not in obj.tokens and obj.tokens:
            self.strays += 1
        return self._settle(obj)

    def apply_object_event(self, room: str, event: ObjectEvent) -> None:
        """An object event under ``room`` (admitted): the object's last event and whether it is lifted."""
        obj = self._track(event.object)
        obj.last_event = event.__struct_config__.tag  # type: ignore[assignment]
        if isinstance(event, ObjectLifted):
            obj.lifted = True
        elif isinstance(event, ObjectAppeared):
            obj.lifted = False

    def _settle(self, obj: Whereabouts) -> list[Any]:
        """Apply the containment rule to ``obj``; an :class:`ObjectChangedRoom` when it changed rooms."""
        target: str | None = None
        if obj.pose_room is not None and obj.pose_room in obj.tokens:
            target = obj.pose_room
        elif obj.room is None and obj.tokens:
            target = min(obj.tokens)  # a token and no pose yet: the room it is known in
        if target is None or target == obj.room:
            return []
        previous = obj.room
        now, hlc = self._clock()
        obj.room = target
        obj.since = now
        self.changed.add("room")
        if previous is None:
            return []
        obj.changes += 1
        self.seq += 1
        return [ObjectChangedRoom(object=obj.id, seq=self.seq, time=now, from_room=previous, room=target, hlc=hlc)]

    # ---------------------------------------------------------------- views

    def view(self, object_id: str, now: float | None = None) -> dict[str, Any]:
        """One object as a JSON-ready dict (see docs/queries.md); an unknown id is a :class:`QueryError`."""
        obj = self.objects.get(object_id)
        if obj is None:
            raise QueryError(self.unknown(object_id))
        return self._view(obj, time.time() if now is None else now)

    def views(self, now: float | None = None, *, room: str | None = None) -> list[dict[str, Any]]:
        """Every object, by id (only those in ``room`` when given)."""
        now = time.time() if now is None else now
        objects = self.objects
        return [self._view(objects[o], now) for o in sorted(objects) if room is None or objects[o].room == room]

    def _view(self, obj: Whereabouts, now: float) -> dict[str, Any]:
        pose = obj.pose
        return {
            "id": obj.id,
            "kind": obj.kind,
            "room": obj.room,
            "since": obj.since,
            "alive": obj.alive,
            "lifted": obj.lifted,
            "last_event": obj.last_event,
            "pose": pose,
            "pose_room": obj.pose_room,
            "age_s": None if pose is None else max(0.0, now - pose.time),
            "tokens": sorted(obj.tokens),
        }

    def where(self, object_id: str) -> dict[str, Any]:
        """The room and pose of one object."""
        obj = self.objects.get(object_id)
        if obj is None:
            raise QueryError(self.unknown(object_id))
        return {"object": obj.id, "room": obj.room, "since": obj.since, "alive": obj.alive, "pose": obj.pose}

    def unknown(self, object_id: str) -> str:
        known = ", ".join(sorted(self.objects)) or "none yet"
        return f"unknown object {object_id!r}: the building knows no object of that id (known: {known})"

    def present(self, obj: Whereabouts) -> bool:
        """Whether the object counts as in its room: it has one and is not lost."""
        return obj.room is not None and obj.alive is not False

    def by_room(self) -> dict[str, list[str]]:
        """``{room: [ids of the objects in it]}`` for every room of the building (empty ones too), lost ones out."""
        rooms: dict[str, list[str]] = {room: [] for room in self.rooms}
        for object_id in sorted(self.objects):
            obj = self.objects[object_id]
            if self.present(obj):
                rooms.setdefault(obj.room, []).append(object_id)  # type: ignore[arg-type]
        return rooms

    def in_room(self, room: str) -> dict[str, Any]:
        """``{"room": …, "objects": [ids]}``; a room the building does not have is a :class:`QueryError`."""
        if room not in self._room_set:
            raise QueryError(f"unknown room {room!r}: the building's rooms are {', '.join(self.rooms)}")
        return {"room": room, "objects": self.by_room()[room]}
