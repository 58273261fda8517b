"""The room's current context, kept from poses, object events, liveliness and floor events.

Pure Python plus numpy, no I/O and no threads (the agent serialises access).
:meth:`ContextState.update_pose`, :meth:`~ContextState.apply_object_event`,
:meth:`~ContextState.set_token` and :meth:`~ContextState.evaluate_facing` return
the derived :data:`~roomsense.protocol.messages.ContextEvent` values they caused,
numbered by the state's own counter.

Rules, with their hysteresis:

* zones: an object enters a zone when the circle of radius ``k * sigma_xy``
  around its pose lies wholly inside the polygon, and leaves it only when that
  circle lies wholly outside (``k`` is ``context.zone_sigma_k``, 2 by default);
* proximity: two objects become near at a distance ``<= proximity_cm`` and stop
  being near beyond ``proximity_cm + proximity_hysteresis_cm``; candidates come
  from a bucket grid, so an update costs the same whatever the room holds;
* facing: an object with a known heading faces a target (another object, or a
  zone's centroid when it is not inside that zone) when the bearing to it is
  within ``facing_deg`` of the heading and it is at most ``facing_range_cm``
  away; facing ends beyond ``facing_deg + facing_hysteresis_deg`` or
  ``facing_range_cm + proximity_hysteresis_cm``. Facing is evaluated for the
  objects that moved since the last :meth:`ContextState.evaluate_facing`, in
  one vectorised pass over a numpy cell list (cells of the facing range), so a
  burst of poses costs one evaluation per moved object and its neighbours;
* liveness: an object whose liveliness token disappears is lost
  (``ObjectLost``); its zone, proximity and facing relations end with it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np

from roomsense.protocol.deployment import ContextConfig, Deployment
from roomsense.protocol.messages import (
    ContextEvent,
    FacingBegan,
    FacingEnded,
    FloorEvent,
    ObjectAppeared,
    ObjectEvent,
    ObjectLifted,
    ObjectLost,
    ObjectMoved,
    ObjectPlaced,
    Occupancy,
    PlayerEntered,
    PlayerLeft,
    Pose,
    ProximityBegan,
    ProximityEnded,
    ZoneEntered,
    ZoneLeft,
)

from .errors import ContextError, QueryError
from .grid import BucketGrid
from .zones import ZoneIndex, ZoneShape

TERMINAL_ESTIMATORS = frozenset({"sa", "wa", "ml", "nls"})
"""Estimators of the location server: a pose made by one of them is a terminal's location."""

Clock = Callable[[], tuple[float, str]]
_CELL_OFFSET = 1 << 20
_CELL_SPAN = 1 << 22


def wall_clock() -> tuple[float, str]:
    return time.time(), ""


@dataclass(frozen=True)
class StateSettings:
    proximity_cm: float = 150.0
    proximity_hysteresis_cm: float = 10.0
    facing_deg: float = 30.0
    facing_hysteresis_deg: float = 5.0
    facing_range_cm: float = 800.0
    zone_sigma_k: float = 2.0

    def __post_init__(self) -> None:
        for name in ("proximity_cm", "facing_range_cm"):
            if not getattr(self, name) > 0:
                raise ContextError(f"[context] {name} must be > 0, got {getattr(self, name)}")
        for name in ("proximity_hysteresis_cm", "facing_hysteresis_deg", "zone_sigma_k"):
            if not getattr(self, name) >= 0:
                raise ContextError(f"[context] {name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.facing_deg <= 180:
            raise ContextError(f"[context] facing_deg must be in (0, 180], got {self.facing_deg}")

    @classmethod
    def from_config(cls, config: ContextConfig) -> StateSettings:
        return cls(
            proximity_cm=config.proximity_cm,
            proximity_hysteresis_cm=config.proximity_hysteresis_cm,
            facing_deg=config.facing_deg,
            facing_hysteresis_deg=config.facing_hysteresis_deg,
            facing_range_cm=config.facing_range_cm,
            zone_sigma_k=config.zone_sigma_k,
        )


@dataclass(slots=True)
class Tracked:
    """What the state knows about one object (or terminal)."""

    id: str
    row: int
    kind: str
    pose: Pose | None = None
    received: float = 0.0
    token: bool | None = None
    lifted: bool = False
    last_event: str = ""
    zones: set[str] = field(default_factory=set)
    near: set[str] = field(default_factory=set)
    facing: set[tuple[str, str]] = field(default_factory=set)
    faced_by: set[str] = field(default_factory=set)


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
        self._clock = clock
        self._seq = seq_base
        self._terminal_ids = frozenset(terminals)
        self._objects: dict[str, Tracked] = {}
        self._by_row: list[str] = []
        self._near_begin2 = self.settings.proximity_cm**2
        self._near_end2 = (self.settings.proximity_cm + self.settings.proximity_hysteresis_cm) ** 2
        self._grid = BucketGrid(self.settings.proximity_cm + self.settings.proximity_hysteresis_cm)
        self._capacity = 0
        self._pos = np.zeros((0, 2))
        self._dir = np.zeros((0, 2))
        self._aims = np.zeros(0, dtype=bool)
        self._active = np.zeros(0, dtype=bool)
        self._dirty: set[str] = set()
        zone_list = list(self.zone_index.zones.values())
        self._zone_ids = [zone.id for zone in zone_list]
        self._zone_centroids = np.array([zone.centroid for zone in zone_list]).reshape(-1, 2)
        self.tiles: dict[tuple[str, int], tuple[str, str]] = {}
        """(floor, tile) → (player, tag)."""
        self.players: dict[str, tuple[str, int]] = {}
        """player → (floor, tile)."""
        self.changed: set[str] = set()
        """Names of the predicates changed since the caller last cleared this set."""
        self.stale_poses = 0

    @classmethod
    def for_deployment(cls, deployment: Deployment, **kwargs: Any) -> ContextState:
        zones = [ZoneShape(zone.id, tuple(zone.polygon), zone.kind) for zone in deployment.zones]
        terminals = [terminal.id for terminal in deployment.terminals]
        return cls(StateSettings.from_config(deployment.context), zones, terminals=terminals, **kwargs)

    # ---------------------------------------------------------------- bookkeeping

    @property
    def seq(self) -> int:
        """The number of the last context event made."""
        return self._seq

    def _event(self, cls: type, **fields: Any) -> Any:
        self._seq += 1
        now, hlc = self._clock()
        return cls(seq=self._seq, time=now, hlc=hlc, **fields)

    def _track(self, object_id: str, kind: str) -> Tracked:
        tracked = self._objects.get(object_id)
        if tracked is None:
            row = len(self._by_row)
            if row >= self._capacity:
                self._grow(max(64, 2 * self._capacity))
            tracked = Tracked(object_id, row, kind)
            self._objects[object_id] = tracked
            self._by_row.append(object_id)
        return tracked

    def _grow(self, capacity: int) -> None:
        extra = capacity - self._capacity
        self._pos = np.concatenate([self._pos, np.zeros((extra, 2))])
        self._dir = np.concatenate([self._dir, np.zeros((extra, 2))])
        self._aims = np.concatenate([self._aims, np.zeros(extra, dtype=bool)])
        self._active = np.concatenate([self._active, np.zeros(extra, dtype=bool)])
        self._capacity = capacity

    def _kind_of(self, object_id: str, pose: Pose) -> str:
        if object_id in self._terminal_ids or pose.estimator in TERMINAL_ESTIMATORS:
            return "terminal"
        return "object"

    # ---------------------------------------------------------------- inputs

    def update_pose(self, pose: Pose, received: float | None = None) -> list[Any]:
        """Take a new pose; returns the zone and proximity events it caused. Stale poses are ignored."""
        object_id = pose.object
        tracked = self._objects.get(object_id)
        if tracked is None:
            tracked = self._track(object_id, self._kind_of(object_id, pose))
        else:
            old = tracked.pose
            if old is not None and pose.seq <= old.seq and pose.time <= old.time:
                self.stale_poses += 1
                return []
        tracked.pose = pose
        tracked.received = time.time() if received is None else received
        tracked.lifted = False
        x, y = pose.x, pose.y
        row = tracked.row
        self._pos[row, 0] = x
        self._pos[row, 1] = y
        self._active[row] = True
        if pose.heading is None:
            self._aims[row] = False
        else:
            angle = math.radians(pose.heading)
            self._dir[row, 0] = math.cos(angle)
            self._dir[row, 1] = math.sin(angle)
            self._aims[row] = True
        self._dirty.add(object_id)
        self.changed.add("pose")
        if tracked.kind == "terminal":
            self.changed.add("location")
        events: list[Any] = []
        if self.zone_index.zones:
            self._update_zones(tracked, x, y, self.settings.zone_sigma_k * pose.sigma_xy, events)
        self._update_proximity(tracked, x, y, events)
        return events

    def _update_zones(self, tracked: Tracked, x: float, y: float, radius: float, events: list[Any]) -> None:
        zones = self.zone_index.zones
        inside = tracked.zones
        if inside:
            for zone_id in list(inside):
                if zones[zone_id].circle_outside(x, y, radius):
                    inside.discard(zone_id)
                    events.append(self._event(ZoneLeft, object=tracked.id, zone=zone_id))
                    self.changed.add("in-zone")
        for zone in self.zone_index.candidates(x, y):
            if zone.id not in inside and zone.circle_inside(x, y, radius):
                inside.add(zone.id)
                events.append(self._event(ZoneEntered, object=tracked.id, zone=zone.id))
                self.changed.add("in-zone")

    def _update_proximity(self, tracked: Tracked, x: float, y: float, events: list[Any]) -> None:
        object_id = tracked.id
        self._grid.move(object_id, x, y)
        objects = self._objects
        near = tracked.near
        if near:
            for other_id in list(near):
                other = objects[other_id].pose
                assert other is not None
                d2 = (other.x - x) ** 2 + (other.y - y) ** 2
                if d2 > self._near_end2:
                    self._unpair(tracked, objects[other_id], math.sqrt(d2), events)
        begin2 = self._near_begin2
        for other_id in self._grid.around(x, y):
            if other_id == object_id or other_id in near:
                continue
            other_tracked = objects[other_id]
            other = other_tracked.pose
            assert other is not None
            d2 = (other.x - x) ** 2 + (other.y - y) ** 2
            if d2 <= begin2:
                near.add(other_id)
                other_tracked.near.add(object_id)
                events.append(self._event(ProximityBegan, object=object_id, other=other_id, distance=math.sqrt(d2)))
                self.changed.add("near")

    def _unpair(self, tracked: Tracked, other: Tracked, distance: float, events: list[Any]) -> None:
        tracked.near.discard(other.id)
        other.near.discard(tracked.id)
        events.append(self._event(ProximityEnded, object=tracked.id, other=other.id, distance=distance))
        self.changed.add("near")

    def apply_object_event(self, event: ObjectEvent, received: float | None = None) -> list[Any]:
        """An object agent's event: poses inside it update the state; lifts are remembered."""
        tracked = self._objects.get(event.object)
        events: list[Any] = []
        if isinstance(event, ObjectAppeared | ObjectMoved | ObjectPlaced):
            pose = event.pose
            if pose.seq < event.seq:  # the pose rode on this event: it is as new as the event
                pose = msgspec.structs.replace(pose, seq=event.seq)
            events = self.update_pose(pose, received)
            tracked = self._objects[event.object]
        elif isinstance(event, ObjectLifted):
            if tracked is None:
                if event.last is None:
                    return []
                events = self.update_pose(event.last, received)
                tracked = self._objects[event.object]
            tracked.lifted = True
            self.changed.add("lifted")
        if tracked is not None:
            tracked.last_event = event.__struct_config__.tag  # type: ignore[attr-defined]
        return events

    def set_token(self, object_id: str, alive: bool, kind: str = "object") -> list[Any]:
        """A liveliness token appeared or went. A gone token makes the object lost and ends its relations."""
        tracked = self._objects.get(object_id)
        if alive:
            if tracked is None:
                tracked = self._track(object_id, kind)
            tracked.token = True
            self.changed.add("alive")
            return []
        if tracked is None or tracked.token is False:
            return []
        tracked.token = False
        self.changed.add("alive")
        events: list[Any] = [self._event(ObjectLost, object=object_id)]
        self._detach(tracked, events)
        return events

    def _detach(self, tracked: Tracked, events: list[Any]) -> None:
        """End every relation of an object that is gone and take it out of the spatial indexes."""
        for zone_id in sorted(tracked.zones):
            events.append(self._event(ZoneLeft, object=tracked.id, zone=zone_id))
            self.changed.add("in-zone")
        tracked.zones.clear()
        for other_id in sorted(tracked.near):
            other = self._objects[other_id]
            distance = _distance(tracked.pose, other.pose)
            self._unpair(tracked, other, distance, events)
        for kind, target in sorted(tracked.facing):
            events.append(self._event(FacingEnded, object=tracked.id, target=target, target_kind=kind))
            self.changed.add("facing")
        tracked.facing.clear()
        for viewer_id in sorted(tracked.faced_by):
            self._unface(self._objects[viewer_id], "object", tracked.id, events)
        self._grid.remove(tracked.id)
        self._active[tracked.row] = False
        self._aims[tracked.row] = False
        self._dirty.discard(tracked.id)

    def apply_floor_event(self, event: FloorEvent) -> None:
        key = (event.floor, event.tile)
        if isinstance(event, PlayerEntered):
            previous = self.players.get(event.object)
            if previous is not None and self.tiles.get(previous, ("",))[0] == event.object:
                del self.tiles[previous]
            self.tiles[key] = (event.object, event.tag)
            self.players[event.object] = key
        elif isinstance(event, PlayerLeft):
            if self.tiles.get(key, ("",))[0] == event.object:
                del self.tiles[key]
            if self.players.get(event.object) == key:
                del self.players[event.object]
        self.changed.add("on-tile")

    def apply_occupancy(self, occupancy: Occupancy) -> None:
        """A floor's full snapshot replaces what the state knew of that floor."""
        floor = occupancy.floor
        for key in [key for key in self.tiles if key[0] == floor]:
            player = self.tiles.pop(key)[0]
            if self.players.get(player) == key:
                del self.players[player]
        for tile in occupancy.tiles:
            self.tiles[(floor, tile.tile)] = (tile.player, tile.tag)
            self.players[tile.player] = (floor, tile.tile)
        self.changed.add("on-tile")

    # ---------------------------------------------------------------- facing

    def evaluate_facing(self) -> list[Any]:
        """Facing relations of the objects that moved since the last call (as viewers and as targets).

        Candidates come from a cell list built with numpy (cells of the facing
        range, the 3 x 3 block around each moved object), so the cost grows with
        the moved objects and their neighbours, not with the room's population.
        """
        if not self._dirty:
            return []
        dirty = sorted(self._dirty, key=lambda object_id: self._objects[object_id].row)
        self._dirty.clear()
        rows = np.fromiter((self._objects[o].row for o in dirty), dtype=np.intp, count=len(dirty))
        s = self.settings
        cos_begin = math.cos(math.radians(s.facing_deg))
        cos_end = math.cos(math.radians(min(180.0, s.facing_deg + s.facing_hysteresis_deg)))
        range_begin = s.facing_range_cm
        range_end = s.facing_range_cm + s.proximity_hysteresis_cm
        events: list[Any] = []
        self._keep_facing(dirty, cos_end, range_end, events)
        viewers, targets = self._candidate_pairs(rows, range_end)
        if viewers.size:
            by_row = self._by_row
            objects = self._objects
            for i in np.flatnonzero(self._faces(viewers, targets, cos_begin, range_begin)):
                self._face(objects[by_row[viewers[i]]], "object", by_row[targets[i]], events)
            for i in np.flatnonzero(self._faces(targets, viewers, cos_begin, range_begin)):
                self._face(objects[by_row[targets[i]]], "object", by_row[viewers[i]], events)
        if self._zone_ids:
            self._evaluate_zone_facing(dirty, rows, cos_begin, cos_end, range_begin, range_end, events)
        return events

    def _faces(self, viewers: np.ndarray, targets: np.ndarray, cos_min: float, range_max: float) -> np.ndarray:
        """Per pair: does ``viewers[i]`` face ``targets[i]`` within the angle and range limits?"""
        offset = self._pos[targets] - self._pos[viewers]
        dist = np.hypot(offset[:, 0], offset[:, 1])
        safe = np.where(dist > 0, dist, 1.0)
        cos = (offset[:, 0] * self._dir[viewers, 0] + offset[:, 1] * self._dir[viewers, 1]) / safe
        usable = self._aims[viewers] & self._active[targets] & self._active[viewers] & (dist > 0)
        return usable & (dist <= range_max) & (cos >= cos_min)

    def _keep_facing(self, dirty: Sequence[str], cos_end: float, range_end: float, events: list[Any]) -> None:
        """End the object-facing relations of moved objects (either side) that no longer hold."""
        objects = self._objects
        pairs: set[tuple[int, int]] = set()
        for object_id in dirty:
            tracked = objects[object_id]
            for kind, target in tracked.facing:
                if kind == "object":
                    pairs.add((tracked.row, objects[target].row))
            for viewer_id in tracked.faced_by:
                pairs.add((objects[viewer_id].row, tracked.row))
        if not pairs:
            return
        listed = sorted(pairs)
        both = np.array(listed, dtype=np.intp)
        keep = self._faces(both[:, 0], both[:, 1], cos_end, range_end)
        by_row = self._by_row
        for (viewer_row, target_row), kept in zip(listed, keep, strict=True):
            if not kept:
                self._unface(objects[by_row[viewer_row]], "object", by_row[target_row], events)

    def _candidate_pairs(self, rows: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
        """(moved row, other row) pairs whose cells are neighbours in a grid of side ``reach``."""
        count = len(self._by_row)
        active = np.flatnonzero(self._active[:count])
        rows = rows[self._active[rows]]
        if active.size < 2 or rows.size == 0:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        cells = np.floor(self._pos[active] / reach).astype(np.int64) + _CELL_OFFSET
        keys = cells[:, 0] * _CELL_SPAN + cells[:, 1]
        order = np.argsort(keys, kind="stable")
        sorted_keys, sorted_rows = keys[order], active[order]
        moved = np.floor(self._pos[rows] / reach).astype(np.int64) + _CELL_OFFSET
        viewers, targets = [], []
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                wanted = (moved[:, 0] + dx) * _CELL_SPAN + moved[:, 1] + dy
                lo = np.searchsorted(sorted_keys, wanted, "left")
                counts = np.searchsorted(sorted_keys, wanted, "right") - lo
                total = int(counts.sum())
                if total == 0:
                    continue
                firsts = np.repeat(lo, counts)
                steps = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
                viewers.append(np.repeat(rows, counts))
                targets.append(sorted_rows[firsts + steps])
        if not viewers:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        v, t = np.concatenate(viewers), np.concatenate(targets)
        distinct = v != t
        return v[distinct], t[distinct]

    def _evaluate_zone_facing(
        self,
        dirty: Sequence[str],
        rows: np.ndarray,
        cos_begin: float,
        cos_end: float,
        range_begin: float,
        range_end: float,
        events: list[Any],
    ) -> None:
        offsets = self._zone_centroids[None, :, :] - self._pos[rows][:, None, :]
        dist = np.hypot(offsets[..., 0], offsets[..., 1])
        safe = np.where(dist > 0, dist, 1.0)
        cos = (offsets[..., 0] * self._dir[rows, 0:1] + offsets[..., 1] * self._dir[rows, 1:2]) / safe
        aims = self._aims[rows][:, None]
        begin = aims & (dist <= range_begin) & (cos >= cos_begin)
        keep = aims & (dist <= range_end) & (cos >= cos_end)
        for i, viewer_id in enumerate(dirty):
            viewer = self._objects[viewer_id]
            for k, zone_id in enumerate(self._zone_ids):
                now_facing = ("zone", zone_id) in viewer.facing
                wanted = zone_id not in viewer.zones and (keep[i, k] if now_facing else begin[i, k])
                if wanted and not now_facing:
                    self._face(viewer, "zone", zone_id, events)
                elif now_facing and not wanted:
                    self._unface(viewer, "zone", zone_id, events)

    def _face(self, viewer: Tracked, kind: str, target: str, events: list[Any]) -> None:
        if (kind, target) in viewer.facing:
            return
        viewer.facing.add((kind, target))
        if kind == "object":
            self._objects[target].faced_by.add(viewer.id)
        events.append(self._event(FacingBegan, object=viewer.id, target=target, target_kind=kind))
        self.changed.add("facing")

    def _unface(self, viewer: Tracked, kind: str, target: str, events: list[Any]) -> None:
        viewer.facing.discard((kind, target))
        if kind == "object":
            self._objects[target].faced_by.discard(viewer.id)
        events.append(self._event(FacingEnded, object=viewer.id, target=target, target_kind=kind))
        self.changed.add("facing")

    # ---------------------------------------------------------------- queries

    def __len__(self) -> int:
        return len(self._objects)

    def __contains__(self, object_id: str) -> bool:
        return object_id in self._objects

    def object_ids(self) -> list[str]:
        return sorted(self._objects)

    def tracked(self, object_id: str) -> Tracked:
        try:
            return self._objects[object_id]
        except KeyError:
            raise QueryError(f"unknown object {object_id!r}") from None

    def view(self, object_id: str, now: float | None = None) -> dict[str, Any]:
        """One object as a JSON-ready dict (see docs/queries.md)."""
        tracked = self.tracked(object_id)
        return self._view(tracked, time.time() if now is None else now)

    def _view(self, tracked: Tracked, now: float) -> dict[str, Any]:
        pose = tracked.pose
        tile = self.players.get(tracked.id)
        view: dict[str, Any] = {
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
        return view

    def views(self, now: float | None = None, *, kind: str | None = None) -> list[dict[str, Any]]:
        now = time.time() if now is None else now
        return [
            self._view(self._objects[o], now)
            for o in sorted(self._objects)
            if kind is None or self._objects[o].kind == kind
        ]

    def in_zone(self, zone_id: str) -> list[str]:
        if zone_id not in self.zone_index.zones:
            raise QueryError(f"unknown zone {zone_id!r} (known: {', '.join(sorted(self.zone_index.zones)) or 'none'})")
        return sorted(o.id for o in self._objects.values() if zone_id in o.zones)

    def zones_of(self) -> dict[str, list[str]]:
        return {zone_id: self.in_zone(zone_id) for zone_id in sorted(self.zone_index.zones)}

    def near_pairs(self) -> list[tuple[str, str, float]]:
        pairs = []
        for tracked in self._objects.values():
            for other_id in tracked.near:
                if tracked.id < other_id:
                    pairs.append((tracked.id, other_id, _distance(tracked.pose, self._objects[other_id].pose)))
        return sorted(pairs)

    def facing_pairs(self) -> list[tuple[str, str, str]]:
        """(viewer, target, target kind) for every facing relation."""
        return sorted((o.id, target, kind) for o in self._objects.values() for kind, target in o.facing)

    def nearest(self, x: float, y: float, k: int, *, exclude: str | None = None) -> list[tuple[str, float]]:
        """The ``k`` objects with a pose nearest to (x, y), nearest first, with their distances."""
        if k < 1:
            raise QueryError(f"k must be >= 1, got {k}")
        count = len(self._by_row)
        active = self._active[:count].copy()
        if exclude is not None and exclude in self._objects:
            active[self._objects[exclude].row] = False
        rows = np.flatnonzero(active)
        if rows.size == 0:
            return []
        d = np.hypot(self._pos[rows, 0] - x, self._pos[rows, 1] - y)
        if rows.size > k:
            part = np.argpartition(d, k - 1)[:k]
            rows, d = rows[part], d[part]
        order = np.lexsort((rows, d))
        return [(self._by_row[int(rows[i])], float(d[i])) for i in order]

    def nearest_to(self, object_id: str, k: int) -> list[tuple[str, float]]:
        pose = self.tracked(object_id).pose
        if pose is None:
            raise QueryError(f"object {object_id!r} has no pose yet")
        return self.nearest(pose.x, pose.y, k, exclude=object_id)

    def tiles_view(self) -> list[dict[str, Any]]:
        return [
            {"floor": floor, "tile": tile, "player": player, "tag": tag}
            for (floor, tile), (player, tag) in sorted(self.tiles.items())
        ]


def _distance(a: Pose | None, b: Pose | None) -> float:
    if a is None or b is None:
        return math.nan
    return math.hypot(a.x - b.x, a.y - b.y)


__all__ = ["TERMINAL_ESTIMATORS", "ContextEvent", "ContextState", "StateSettings", "Tracked", "wall_clock"]
