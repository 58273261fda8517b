"""Facing: which objects and zones each object's heading points at.

An object with a known heading faces a target (another object, or a zone's
centroid when it is not inside that zone) when the bearing to it is within
``facing_deg`` of the heading and it is at most ``facing_range_cm`` away; facing
ends beyond ``facing_deg + facing_hysteresis_deg`` or ``facing_range_cm +
proximity_hysteresis_cm``. Facing is evaluated for the objects that moved since
the last :meth:`Facing.evaluate`, in one vectorised pass over a numpy cell list
(cells of the facing range), so a burst of poses costs one evaluation per moved
object and its neighbours.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from roomsense.protocol.messages import FacingBegan, FacingEnded

from .events import EventSource
from .roster import Roster, Tracked
from .settings import StateSettings
from .zones import ZoneShape

_CELL_OFFSET = 1 << 20
_CELL_SPAN = 1 << 22


class Facing:
    """Keeps each :attr:`Tracked.facing` and :attr:`Tracked.faced_by` from the roster's arrays."""

    def __init__(
        self, roster: Roster, events: EventSource, settings: StateSettings, zones: Sequence[ZoneShape]
    ) -> None:
        self._roster = roster
        self._events = events
        self._cos_begin = math.cos(math.radians(settings.facing_deg))
        self._cos_end = math.cos(math.radians(min(180.0, settings.facing_deg + settings.facing_hysteresis_deg)))
        self._range_begin = settings.facing_range_cm
        self._range_end = settings.facing_range_cm + settings.proximity_hysteresis_cm
        self._zone_ids = [zone.id for zone in zones]
        self._zone_centroids = np.array([zone.centroid for zone in zones]).reshape(-1, 2)
        self.moved: set[str] = set()
        """The objects whose pose changed since the last evaluation."""

    def evaluate(self) -> list[Any]:
        """Facing relations of the objects that moved since the last call (as viewers and as targets).

        Candidates come from a cell list built with numpy (cells of the facing
        range, the 3 x 3 block around each moved object), so the cost grows with
        the moved objects and their neighbours, not with the room's population.
        """
        if not self.moved:
            return []
        objects = self._roster.objects
        dirty = sorted(self.moved, key=lambda object_id: objects[object_id].row)
        self.moved.clear()
        rows = np.fromiter((objects[o].row for o in dirty), dtype=np.intp, count=len(dirty))
        events: list[Any] = []
        self._keep_facing(dirty, events)
        viewers, targets = self._candidate_pairs(rows, self._range_end)
        if viewers.size:
            by_row = self._roster.by_row
            cos_begin, range_begin = self._cos_begin, self._range_begin
            for i in np.flatnonzero(self._faces(viewers, targets, cos_begin, range_begin)):
                self._face(objects[by_row[viewers[i]]], "object", by_row[targets[i]], events)
            for i in np.flatnonzero(self._faces(targets, viewers, cos_begin, range_begin)):
                self._face(objects[by_row[targets[i]]], "object", by_row[viewers[i]], events)
        if self._zone_ids:
            self._evaluate_zones(dirty, rows, events)
        return events

    def _faces(self, viewers: np.ndarray, targets: np.ndarray, cos_min: float, range_max: float) -> np.ndarray:
        """Per pair: does ``viewers[i]`` face ``targets[i]`` within the angle and range limits?"""
        roster = self._roster
        pos, direction, active = roster.pos, roster.dir, roster.active
        offset = pos[targets] - pos[viewers]
        dist = np.hypot(offset[:, 0], offset[:, 1])
        safe = np.where(dist > 0, dist, 1.0)
        cos = (offset[:, 0] * direction[viewers, 0] + offset[:, 1] * direction[viewers, 1]) / safe
        usable = roster.aims[viewers] & active[targets] & active[viewers] & (dist > 0)
        return usable & (dist <= range_max) & (cos >= cos_min)

    def _keep_facing(self, dirty: Sequence[str], events: list[Any]) -> None:
        """End the object-facing relations of moved objects (either side) that no longer hold."""
        objects = self._roster.objects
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
        keep = self._faces(both[:, 0], both[:, 1], self._cos_end, self._range_end)
        by_row = self._roster.by_row
        for (viewer_row, target_row), kept in zip(listed, keep, strict=True):
            if not kept:
                self._unface(objects[by_row[viewer_row]], "object", by_row[target_row], events)

    def _candidate_pairs(self, rows: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
        """(moved row, other row) pairs whose cells are neighbours in a grid of side ``reach``."""
        roster = self._roster
        count = len(roster.by_row)
        active = np.flatnonzero(roster.active[:count])
        rows = rows[roster.active[rows]]
        if active.size < 2 or rows.size == 0:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        cells = np.floor(roster.pos[active] / reach).astype(np.int64) + _CELL_OFFSET
        keys = cells[:, 0] * _CELL_SPAN + cells[:, 1]
        order = np.argsort(keys, kind="stable")
        sorted_keys, sorted_rows = keys[order], active[order]
        moved = np.floor(roster.pos[rows] / reach).astype(np.int64) + _CELL_OFFSET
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

    def _evaluate_zones(self, dirty: Sequence[str], rows: np.ndarray, events: list[Any]) -> None:
        roster = self._roster
        offsets = self._zone_centroids[None, :, :] - roster.pos[rows][:, None, :]
        dist = np.hypot(offsets[..., 0], offsets[..., 1])
        safe = np.where(dist > 0, dist, 1.0)
        cos = (offsets[..., 0] * roster.dir[rows, 0:1] + offsets[..., 1] * roster.dir[rows, 1:2]) / safe
        aims = roster.aims[rows][:, None]
        begin = aims & (dist <= self._range_begin) & (cos >= self._cos_begin)
        keep = aims & (dist <= self._range_end) & (cos >= self._cos_end)
        objects = roster.objects
        for i, viewer_id in enumerate(dirty):
            viewer = objects[viewer_id]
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
            self._roster.objects[target].faced_by.add(viewer.id)
        events.append(self._events.make(FacingBegan, object=viewer.id, target=target, target_kind=kind))
        self._events.changed.add("facing")

    def _unface(self, viewer: Tracked, kind: str, target: str, events: list[Any]) -> None:
        viewer.facing.discard((kind, target))
        if kind == "object":
            self._roster.objects[target].faced_by.discard(viewer.id)
        events.append(self._events.make(FacingEnded, object=viewer.id, target=target, target_kind=kind))
        self._events.changed.add("facing")

    def end_all(self, tracked: Tracked, out: list[Any]) -> None:
        """A gone object faces nothing (ended in target order), and its viewers stop facing it (in id order)."""
        objects = self._roster.objects
        for kind, target in sorted(tracked.facing):
            if kind == "object":
                objects[target].faced_by.discard(tracked.id)
            out.append(self._events.make(FacingEnded, object=tracked.id, target=target, target_kind=kind))
            self._events.changed.add("facing")
        tracked.facing.clear()
        for viewer_id in sorted(tracked.faced_by):
            self._unface(objects[viewer_id], "object", tracked.id, out)
        self.moved.discard(tracked.id)

    def pairs(self) -> list[tuple[str, str, str]]:
        """(viewer, target, target kind) for every facing relation, sorted."""
        return sorted((o.id, target, kind) for o in self._roster.objects.values() for kind, target in o.facing)
