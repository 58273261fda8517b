"""The tracked objects: one :class:`Tracked` record per id, and one row per object in the arrays the rules read.

Positions, headings and flags live in numpy arrays indexed by an object's row, so
facing and k-nearest are vectorised over the room; a row is never reused, so an
object keeps its row for the state's lifetime. An object is a terminal when the
deployment lists it as one or when its pose was made by one of the location
server's positioning algorithms.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from roomsense.agents.context.errors import QueryError
from roomsense.protocol.location.algorithms import ALGORITHMS
from roomsense.protocol.messages import Pose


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


class Roster:
    """Tracked objects by id and by row; :attr:`pos`, :attr:`dir`, :attr:`aims`, :attr:`active` by row.

    The arrays are replaced when they grow: read them from the roster at each use.
    """

    def __init__(self, terminals: Iterable[str] = ()) -> None:
        self.objects: dict[str, Tracked] = {}
        self.by_row: list[str] = []
        self.pos = np.zeros((0, 2))
        """x, y of each row's latest pose."""
        self.dir = np.zeros((0, 2))
        """cos, sin of each row's heading."""
        self.aims = np.zeros(0, dtype=bool)
        """The row's pose has a heading."""
        self.active = np.zeros(0, dtype=bool)
        """The row has a pose and its object is not lost."""
        self._capacity = 0
        self._terminal_ids = frozenset(terminals)

    def track(self, object_id: str, kind: str) -> Tracked:
        """The record of ``object_id``, made (as ``kind``) with a new row if it is new."""
        tracked = self.objects.get(object_id)
        if tracked is None:
            row = len(self.by_row)
            if row >= self._capacity:
                self._grow(max(64, 2 * self._capacity))
            tracked = Tracked(object_id, row, kind)
            self.objects[object_id] = tracked
            self.by_row.append(object_id)
        return tracked

    def _grow(self, capacity: int) -> None:
        extra = capacity - self._capacity
        self.pos = np.concatenate([self.pos, np.zeros((extra, 2))])
        self.dir = np.concatenate([self.dir, np.zeros((extra, 2))])
        self.aims = np.concatenate([self.aims, np.zeros(extra, dtype=bool)])
        self.active = np.concatenate([self.active, np.zeros(extra, dtype=bool)])
        self._capacity = capacity

    def kind_of(self, object_id: str, pose: Pose) -> str:
        """``terminal`` for a listed terminal or a pose of the location server's algorithms, else ``object``."""
        if object_id in self._terminal_ids or pose.estimator in ALGORITHMS:
            return "terminal"
        return "object"

    def place(self, tracked: Tracked, pose: Pose) -> None:
        """Write the pose into the object's row and make the row active."""
        row = tracked.row
        self.pos[row, 0] = pose.x
        self.pos[row, 1] = pose.y
        self.active[row] = True
        if pose.heading is None:
            self.aims[row] = False
        else:
            angle = math.radians(pose.heading)
            self.dir[row, 0] = math.cos(angle)
            self.dir[row, 1] = math.sin(angle)
            self.aims[row] = True

    def deactivate(self, tracked: Tracked) -> None:
        """Take a gone object out of the vectorised rules (its record and last pose stay)."""
        self.active[tracked.row] = False
        self.aims[tracked.row] = False

    def release(self, tracked: Tracked) -> None:
        """Forget an object that went to another room: its row stays inactive, its id is free to be tracked anew."""
        self.deactivate(tracked)
        if self.objects.get(tracked.id) is tracked:
            del self.objects[tracked.id]

    def get(self, object_id: str) -> Tracked:
        try:
            return self.objects[object_id]
        except KeyError:
            raise QueryError(f"unknown object {object_id!r}") from None

    def nearest(self, x: float, y: float, k: int, *, exclude: str | None = None) -> list[tuple[str, float]]:
        """The ``k`` active objects nearest to (x, y), nearest first (ties by row), with their distances."""
        if k < 1:
            raise QueryError(f"k must be >= 1, got {k}")
        count = len(self.by_row)
        active = self.active[:count].copy()
        if exclude is not None and exclude in self.objects:
            active[self.objects[exclude].row] = False
        rows = np.flatnonzero(active)
        if rows.size == 0:
            return []
        d = np.hypot(self.pos[rows, 0] - x, self.pos[rows, 1] - y)
        if rows.size > k:
            part = np.argpartition(d, k - 1)[:k]
            rows, d = rows[part], d[part]
        order = np.lexsort((rows, d))
        return [(self.by_row[int(rows[i])], float(d[i])) for i in order]

    def __len__(self) -> int:
        return len(self.objects)

    def __contains__(self, object_id: str) -> bool:
        return object_id in self.objects
