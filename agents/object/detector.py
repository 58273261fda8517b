"""Turns an object's stream of poses into context events (the carpet paper's Fig. 3 step).

The detector is pure: it sees one cycle at a time (the pose or ``None``, and
whether any reader read a tag) and says which events that cycle produces.
The agent gives them sequence numbers and timestamps.

- ``ObjectAppeared``: the first fix since start or since the object was lifted.
- ``ObjectMoved``: the object is farther than ``moved_cm`` or turned more than
  ``moved_deg`` from the last reported place (the reference).
- ``ObjectPlaced``: no move for ``placed_after_s`` since the last appear/move;
  reported once per settling, with the latest pose.
- ``ObjectLifted``: ``lifted_after_scans`` consecutive cycles in which working
  readers read no tag at all (cycles where every reader is down do not count:
  a broken object is not a lifted one).

Read noise: a still object's readers flip between neighbouring tags, so single
poses jump by about a tag pitch. Moves are therefore judged on the median of
the last ``window`` poses (per coordinate, heading on the circle), and a move
must also exceed ``sigma_factor`` times the pose's own uncertainty. On the
smart-room carpet this keeps a still stand quiet (under one false move per
100 scans at its worst spot, none at most) while a real move is reported
within ``window // 2 + 1`` scans. Events carry the latest pose as estimated.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from roomsense.protocol.messages import ObjectAppeared, ObjectLifted, ObjectMoved, ObjectPlaced, Pose


def turn_between(a: float | None, b: float | None) -> float:
    """The smallest absolute angle from heading ``a`` to ``b`` (0 when either is unknown)."""
    if a is None or b is None:
        return 0.0
    return abs((b - a + 180.0) % 360.0 - 180.0)


def median_heading(headings: list[float]) -> float:
    """The median of headings on the circle, taken around the newest one (the last)."""
    around = headings[-1]
    offsets = [(h - around + 180.0) % 360.0 - 180.0 for h in headings]
    return (around + statistics.median(offsets)) % 360.0


@dataclass(frozen=True, slots=True)
class Place:
    """Where the detector believes the object is: filtered position and heading."""

    x: float
    y: float
    heading: float | None


@dataclass(frozen=True, slots=True)
class Detected:
    """An event the detector found: its class and the fields beyond object/seq/time/hlc."""

    kind: type
    fields: dict[str, Any]


@dataclass
class EventDetector:
    moved_cm: float = 2.0
    moved_deg: float = 3.0
    placed_after_s: float = 1.0
    lifted_after_scans: int = 3
    window: int = 3
    sigma_factor: float = 2.0
    reference: Place | None = None
    last_pose: Pose | None = None
    present: bool = False
    placed: bool = False
    changed_at: float = 0.0
    empty_cycles: int = 0
    _recent: deque[Pose] = field(default_factory=deque, repr=False)

    def filtered(self) -> Place:
        """The median of the recent poses."""
        poses = list(self._recent)
        headings = [p.heading for p in poses if p.heading is not None]
        return Place(
            statistics.median(p.x for p in poses),
            statistics.median(p.y for p in poses),
            median_heading(headings) if headings else None,
        )

    def observe(self, now: float, pose: Pose | None, *, any_read: bool, any_reader_up: bool = True) -> list[Detected]:
        """Feed one scan cycle; returns the events it produces, in order."""
        events: list[Detected] = []
        if any_read:
            self.empty_cycles = 0
        elif any_reader_up:
            self.empty_cycles += 1
            if self.present and self.empty_cycles >= self.lifted_after_scans:
                events.append(Detected(ObjectLifted, {"last": self.last_pose}))
                self.present = False
                self.placed = False
                self.reference = None
                self._recent.clear()
            return events
        if pose is None:
            return events
        self.last_pose = pose
        self._recent.append(pose)
        while len(self._recent) > max(1, self.window):
            self._recent.popleft()
        if not self.present or self.reference is None:
            self.present = True
            self.placed = False
            self.reference = Place(pose.x, pose.y, pose.heading)
            self.changed_at = now
            events.append(Detected(ObjectAppeared, {"pose": pose}))
            return events
        place = self.filtered()
        distance = math.hypot(place.x - self.reference.x, place.y - self.reference.y)
        turn = turn_between(self.reference.heading, place.heading)
        moved_cm = max(self.moved_cm, self.sigma_factor * pose.sigma_xy)
        moved_deg = max(self.moved_deg, self.sigma_factor * (pose.sigma_heading or 0.0))
        if distance > moved_cm or turn > moved_deg:
            self.reference = place
            self.changed_at = now
            self.placed = False
            events.append(Detected(ObjectMoved, {"pose": pose, "distance": round(distance, 3), "turn": round(turn, 3)}))
        elif not self.placed and now - self.changed_at >= self.placed_after_s:
            self.placed = True
            events.append(Detected(ObjectPlaced, {"pose": pose}))
        return events
