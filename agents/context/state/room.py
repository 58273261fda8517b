"""The room's current context, kept from poses, object events, liveliness and floor events.

Pure Python plus numpy, no I/O and no threads (the agent serialises access).
:meth:`ContextState.update_pose`, :meth:`~ContextState.apply_object_event`,
:meth:`~ContextState.set_token` and :meth:`~ContextState.evaluate_facing` return
the derived :data:`~roomsense.protocol.messages.ContextEvent` values they caused,
numbered by the state's one counter. Each rule is a part of its own:

* zones (:mod:`.membership`): entering and leaving with the uncertainty circle;
* proximity (:mod:`.proximity`): near pairs with a distance hysteresis;
* facing (:mod:`.facing`): objects and zones in view, evaluated in batches;
* floor tiles (:mod:`.tiles`): who stands on which tile;
* liveness (here): an object whose liveliness token disappears is lost
  (``ObjectLost``); its zone, proximity and facing relations end with it;
* rooms (here): an object whose agent says ``ObjectLeaving`` is let go (``ObjectLeftRoom``, its
  relations ended, forgotten: its token's end then is no loss); one whose agent says
  ``ObjectEntering`` is announced (``ObjectEnteredRoom``) with its first pose in this room.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

import msgspec

from roomsense.agents.context.errors import QueryError
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import (
    FacingBegan,
    FloorEvent,
    ObjectAppeared,
    ObjectEnteredRoom,
    ObjectEntering,
    ObjectEvent,
    ObjectLeaving,
    ObjectLeftRoom,
    ObjectLifted,
    ObjectLost,
    ObjectMoved,
    ObjectPlaced,
    Occupancy,
    Pose,
    ProximityBegan,
    ZoneEntered,
)

from .events import Clock, EventSource, wall_clock
from .facing import Facing
from .membership import ZoneMembership
from .proximity import Proximity
from .roster import Roster, Tracked
from .settings import StateSettings
from .tiles import FloorTiles, TileKey
from .zones import ZoneIndex, ZoneShape


class ContextState:
    """Latest poses and the relations derived from them. Not thread-safe: callers hold a lock."""

    def __init__(
        self,
        settings: StateSettings | None = None,
        zones: Iterable[ZoneShape] = (),
        *,
        clock: Clock = wall_clock,
        seq_base: int = 0,
        terminals: Iterable[str] = (),
    ) -> None:
        self.settings = settings or StateSettings()
        self.zone_index = ZoneIndex(zones)
        self._events = EventSource(clock, seq_base)
        self.changed: set[str] = self._events.changed
        """Names of the predicates changed since the caller last cleared this set."""
        self._roster = Roster(terminals)
        self._zones = ZoneMembership(self.zone_index, self._roster, self._events)
        self._proximity = Proximity(
            self._roster, self._events, self.settings.proximity_cm, self.settings.proximity_hysteresis_cm
        )
        self._facing = Facing(self._roster, self._events, self.settings, list(self.zone_index.zones.values()))
        self._tiles = FloorTiles(self.changed)
        self._objects = self._roster.objects
        self._moved = self._facing.moved
        self._arriving: dict[str, str] = {}
        """Objects that said ``ObjectEntering`` and have no pose here yet: the room they come from."""
        self.stale_poses = 0
        self.left = 0
        self.entered = 0

    @classmethod
    def for_deployment(cls, deployment: Deployment, **kwargs: Any) -> ContextState:
        zones = [ZoneShape(zone.id, tuple(zone.polygon), zone.kind) for zone in deployment.zones]
        terminals = [terminal.id for terminal in deployment.terminals]
        return cls(StateSettings.from_config(deployment.context), zones, terminals=terminals, **kwargs)

    @property
    def seq(self) -> int:
        """The number of the last context event made."""
        return self._events.seq

    @property
    def tiles(self) -> dict[TileKey, tuple[str, str]]:
        """(floor, tile) → (player, tag)."""
        return self._tiles.tiles

    @property
    def players(self) -> dict[str, TileKey]:
        """player → (floor, tile)."""
        return self._tiles.players

    # ---------------------------------------------------------------- inputs

    def update_pose(self, pose: Pose, received: float | None = None) -> list[Any]:
        """Take a new pose; returns the zone and proximity events it caused. Stale poses are ignored."""
        object_id = pose.object
        roster = self._roster
        tracked = self._objects.get(object_id)
        if tracked is None:
            tracked = roster.track(object_id, roster.kind_of(object_id, pose))
        else:
            old = tracked.pose
            if old is not None and pose.seq <= old.seq and pose.time <= old.time:
                self.stale_poses += 1
                return []
        tracked.pose = pose
        tracked.received = time.time() if received is None else received
        tracked.lifted = False
        roster.place(tracked, pose)
        self._moved.add(object_id)
        changed = self.changed
        changed.add("pose")
        if tracked.kind == "terminal":
            changed.add("location")
        events: list[Any] = []
        if self._arriving:
            from_room = self._arriving.pop(object_id, None)
            if from_room is not None:
                events.append(self._entered(object_id, from_room, pose))
        x, y = pose.x, pose.y
        if self.zone_index.zones:
            self._zones.update(tracked, x, y, self.settings.zone_sigma_k * pose.sigma_xy, events)
        self._proximity.update(tracked, x, y, events)
        return events

    def apply_object_event(self, event: ObjectEvent, received: float | None = None) -> list[Any]:
        """An object agent's event: poses inside it update the state; lifts are remembered."""
        objects = self._objects
        tracked = objects.get(event.object)
        events: list[Any] = []
        if isinstance(event, ObjectAppeared | ObjectMoved | ObjectPlaced):
            pose = event.pose
            if pose.seq < event.seq:  # the pose rode on this event: it is as new as the event
                pose = msgspec.structs.replace(pose, seq=event.seq)
            events = self.update_pose(pose, received)
            tracked = objects[event.object]
        elif isinstance(event, ObjectLeaving):
            return self._leave(event.object, event.to_room)
        elif isinstance(event, ObjectEntering):
            if tracked is not None and tracked.pose is not None and tracked.pose.seq > event.seq:
                return [self._entered(event.object, event.from_room, tracked.pose)]  # its pose came first
            self._arriving[event.object] = event.from_room
            return []
        elif isinstance(event, ObjectLifted):
            if tracked is None:
                if event.last is None:
                    return []
                events = self.update_pose(event.last, received)
                tracked = objects[event.object]
            tracked.lifted = True
            self.changed.add("lifted")
        if tracked is not None:
            tracked.last_event = str(event.__struct_config__.tag)
        return events

    def set_token(self, object_id: str, alive: bool, kind: str = "object") -> list[Any]:
        """A liveliness token appeared or went. A gone token makes the object lost and ends its relations."""
        tracked = self._objects.get(object_id)
        if alive:
            if tracked is None:
                tracked = self._roster.track(object_id, kind)
            tracked.token = True
            self.changed.add("alive")
            return []
        if tracked is None or tracked.token is False:
            return []
        tracked.token = False
        self.changed.add("alive")
        events: list[Any] = [self._events.make(ObjectLost, object=object_id)]
        self._zones.leave_all(tracked, events)
        self._proximity.end_all(tracked, events)
        self._facing.end_all(tracked, events)
        self._roster.deactivate(tracked)
        return events

    def _leave(self, object_id: str, to_room: str) -> list[Any]:
        """The object went to ``to_room``: its relations end, then it is forgotten (no ``ObjectLost`` follows)."""
        self._arriving.pop(object_id, None)
        tracked = self._objects.get(object_id)
        events: list[Any] = [self._events.make(ObjectLeftRoom, object=object_id, to_room=to_room)]
        self.left += 1
        self.changed.add("alive")
        self.changed.add("pose")
        if tracked is None:
            return events
        self._zones.leave_all(tracked, events)
        self._proximity.end_all(tracked, events)
        self._facing.end_all(tracked, events)
        self._roster.release(tracked)
        return events

    def end_everything(self) -> list[Any]:
        """The context stops: every zone, proximity and facing relation ends now (the events that say so, in id
        order), so that no one counts the time it is down. The objects stay tracked."""
        events: list[Any] = []
        for object_id in sorted(self._objects):
            tracked = self._objects[object_id]
            self._zones.leave_all(tracked, events)
            self._proximity.end_all(tracked, events)
            self._facing.end_all(tracked, events)
        return events

    def announce_everything(self) -> list[Any]:
        """The relations the state holds, as the events that begin them: what a context that starts (after a
        rebuild) tells of the room, since the one before it ended them when it stopped."""
        make = self._events.make
        events: list[Any] = []
        for object_id in sorted(self._objects):
            for zone in sorted(self._objects[object_id].zones):
                events.append(make(ZoneEntered, object=object_id, zone=zone))
        for a, b, how_far in self.near_pairs():
            events.append(make(ProximityBegan, object=a, other=b, distance=how_far))
        for viewer, target, kind in self.facing_pairs():
            events.append(make(FacingBegan, object=viewer, target=target, target_kind=kind))
        return events

    def _entered(self, object_id: str, from_room: str, pose: Pose) -> Any:
        self.entered += 1
        self.changed.add("alive")
        return self._events.make(ObjectEnteredRoom, object=object_id, from_room=from_room, pose=pose)

    def evaluate_facing(self) -> list[Any]:
        """Facing relations of the objects that moved since the last call (see :mod:`.facing`)."""
        return self._facing.evaluate()

    def apply_floor_event(self, event: FloorEvent) -> None:
        self._tiles.apply_event(event)

    def apply_occupancy(self, occupancy: Occupancy) -> None:
        """A floor's full snapshot replaces what the state knew of that floor."""
        self._tiles.apply_occupancy(occupancy)

    # ---------------------------------------------------------------- queries

    def __len__(self) -> int:
        return len(self._roster)

    def __contains__(self, object_id: str) -> bool:
        return object_id in self._roster

    def object_ids(self) -> list[str]:
        return sorted(self._objects)

    def tracked(self, object_id: str) -> Tracked:
        """The record of one object; an unknown one is a :class:`~roomsense.agents.context.errors.QueryError`."""
        return self._roster.get(object_id)

    def view(self, object_id: str, now: float | None = None) -> dict[str, Any]:
        """One object as a JSON-ready dict (see docs/queries.md)."""
        return self._view(self.tracked(object_id), time.time() if now is None else now)

    def views(self, now: float | None = None, *, kind: str | None = None) -> list[dict[str, Any]]:
        """Every object (or every one of ``kind``), by id."""
        now = time.time() if now is None else now
        objects = self._objects
        return [self._view(objects[o], now) for o in sorted(objects) if kind is None or objects[o].kind == kind]

    def _view(self, tracked: Tracked, now: float) -> dict[str, Any]:
        pose = tracked.pose
        tile = self._tiles.players.get(tracked.id)
        return {
            "id": tracked.id,
            "kind": tracked.kind,
            "alive": tracked.token,
            "lifted": tracked.lifted,
            "last_event": tracked.last_event,
            "pose": pose,
            "age_s": None if pose is None else max(0.0, now - pose.time),
            "uncertainty_cm": None if pose is None else self.settings.zone_sigma_k * pose.sigma_xy,
            "zones": sorted(tracked.zones),
            "near": sorted(tracked.near),
            "facing": [{"target": target, "kind": kind} for kind, target in sorted(tracked.facing)],
            "tile": None if tile is None else {"floor": tile[0], "tile": tile[1]},
        }

    def in_zone(self, zone_id: str) -> list[str]:
        return self._zones.members(zone_id)

    def zones_of(self) -> dict[str, list[str]]:
        return self._zones.by_zone()

    def near_pairs(self) -> list[tuple[str, str, float]]:
        return self._proximity.pairs()

    def facing_pairs(self) -> list[tuple[str, str, str]]:
        """(viewer, target, target kind) for every facing relation."""
        return self._facing.pairs()

    def nearest(self, x: float, y: float, k: int, *, exclude: str | None = None) -> list[tuple[str, float]]:
        """The ``k`` objects with a pose nearest to (x, y), nearest first, with their distances."""
        return self._roster.nearest(x, y, k, exclude=exclude)

    def nearest_to(self, object_id: str, k: int) -> list[tuple[str, float]]:
        pose = self.tracked(object_id).pose
        if pose is None:
            raise QueryError(f"object {object_id!r} has no pose yet")
        return self.nearest(pose.x, pose.y, k, exclude=object_id)

    def tiles_view(self) -> list[dict[str, Any]]:
        return self._tiles.view()
