"""Zone membership with hysteresis: which zones each object is in.

An object enters a zone when the circle of radius ``k * sigma_xy`` around its
pose lies wholly inside the polygon, and leaves it only when that circle lies
wholly outside, so a pose that straddles an edge never flaps.
"""

from __future__ import annotations

from typing import Any

from roomsense.agents.context.errors import QueryError
from roomsense.protocol.messages import ZoneEntered, ZoneLeft

from .events import EventSource
from .roster import Roster, Tracked
from .zones import ZoneIndex


class ZoneMembership:
    """Keeps each :attr:`Tracked.zones` from its poses; candidates for entering come from the zone grid."""

    def __init__(self, index: ZoneIndex, roster: Roster, events: EventSource) -> None:
        self.index = index
        self._roster = roster
        self._events = events

    def update(self, tracked: Tracked, x: float, y: float, radius: float, out: list[Any]) -> None:
        """Leave the zones the circle is now wholly outside of, then enter those it is wholly inside."""
        zones = self.index.zones
        inside = tracked.zones
        if inside:
            for zone_id in list(inside):
                if zones[zone_id].circle_outside(x, y, radius):
                    inside.discard(zone_id)
                    out.append(self._events.make(ZoneLeft, object=tracked.id, zone=zone_id))
                    self._events.changed.add("in-zone")
        for zone in self.index.candidates(x, y):
            if zone.id not in inside and zone.circle_inside(x, y, radius):
                inside.add(zone.id)
                out.append(self._events.make(ZoneEntered, object=tracked.id, zone=zone.id))
                self._events.changed.add("in-zone")

    def leave_all(self, tracked: Tracked, out: list[Any]) -> None:
        """A gone object leaves every zone it was in, in zone order."""
        for zone_id in sorted(tracked.zones):
            out.append(self._events.make(ZoneLeft, object=tracked.id, zone=zone_id))
            self._events.changed.add("in-zone")
        tracked.zones.clear()

    def members(self, zone_id: str) -> list[str]:
        """The objects inside ``zone_id``, sorted; an unknown zone is a :class:`QueryError`."""
        if zone_id not in self.index.zones:
            known = ", ".join(sorted(self.index.zones)) or "none"
            raise QueryError(f"unknown zone {zone_id!r} (known: {known})")
        return sorted(o.id for o in self._roster.objects.values() if zone_id in o.zones)

    def by_zone(self) -> dict[str, list[str]]:
        """Every zone, sorted, with the objects inside it."""
        return {zone_id: self.members(zone_id) for zone_id in sorted(self.index.zones)}
