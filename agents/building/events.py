"""The building's own event, published on ``<site>/building/context/events`` (defined with every message)."""

from __future__ import annotations

from roomsense.protocol.messages import BuildingEvent, ObjectChangedRoom

__all__ = ["BuildingEvent", "ObjectChangedRoom"]
