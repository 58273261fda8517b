"""Proximity with hysteresis: which objects are near each other.

Two objects become near at a distance ``<= proximity_cm`` and stop being near
beyond ``proximity_cm + proximity_hysteresis_cm``. Candidates come from a bucket
grid, so an update costs the same whatever the room holds.
"""

from __future__ import annotations

import math
from typing import Any

from roomsense.protocol.messages import Pose, ProximityBegan, ProximityEnded

from .events import EventSource
from .grid import BucketGrid
from .roster import Roster, Tracked


class Proximity:
    """Keeps each :attr:`Tracked.near` (symmetric) from the objects' positions."""

    def __init__(self, roster: Roster, events: EventSource, proximity_cm: float, hysteresis_cm: float) -> None:
        self._objects = roster.objects
        self._events = events
        self._begin2 = proximity_cm**2
        self._end2 = (proximity_cm + hysteresis_cm) ** 2
        self._grid = BucketGrid(proximity_cm + hysteresis_cm)

    def update(self, tracked: Tracked, x: float, y: float, out: list[Any]) -> None:
        """The object is now at (x, y): end the pairs beyond the end distance, begin those within the begin one."""
        object_id = tracked.id
        self._grid.move(object_id, x, y)
        objects = self._objects
        near = tracked.near
        if near:
            end2 = self._end2
            for other_id in list(near):
                other = objects[other_id].pose
                assert other is not None
                d2 = (other.x - x) ** 2 + (other.y - y) ** 2
                if d2 > end2:
                    self._unpair(tracked, objects[other_id], math.sqrt(d2), out)
        begin2 = self._begin2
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
                out.append(self._events.make(ProximityBegan, object=object_id, other=other_id, distance=math.sqrt(d2)))
                self._events.changed.add("near")

    def end_all(self, tracked: Tracked, out: list[Any]) -> None:
        """A gone object is near nothing any more (pairs ended in id order) and leaves the grid."""
        objects = self._objects
        for other_id in sorted(tracked.near):
            other = objects[other_id]
            self._unpair(tracked, other, distance(tracked.pose, other.pose), out)
        self._grid.remove(tracked.id)

    def _unpair(self, tracked: Tracked, other: Tracked, how_far: float, out: list[Any]) -> None:
        tracked.near.discard(other.id)
        other.near.discard(tracked.id)
        out.append(self._events.make(ProximityEnded, object=tracked.id, other=other.id, distance=how_far))
        self._events.changed.add("near")

    def pairs(self) -> list[tuple[str, str, float]]:
        """Every near pair once, ``(a, b, distance)`` with ``a < b``, sorted."""
        objects = self._objects
        found = []
        for tracked in objects.values():
            for other_id in tracked.near:
                if tracked.id < other_id:
                    found.append((tracked.id, other_id, distance(tracked.pose, objects[other_id].pose)))
        return sorted(found)


def distance(a: Pose | None, b: Pose | None) -> float:
    """The distance between two poses; NaN when one is missing."""
    if a is None or b is None:
        return math.nan
    return math.hypot(a.x - b.x, a.y - b.y)
