"""Scripted motion of a simulated object, and the object itself as its readers see the carpet.

Routes (``MotionConfig.route``):

* ``test1``: the carpet paper's first test, the ten true positions of its Table III
  with the true headings of its Table IV, visited in order;
* ``test2``: the second test, 16 headings in 22.5° steps at (166.1, 81) (Table V);
* ``waypoints``: the configured (x, y, heading) stops;
* ``static``: the first waypoint (or the carpet's centre), forever.

The object dwells ``dwell_s`` at each stop, then moves to the next at ``speed_cm_s``
while turning the short way at ``turn_deg_s`` (both end together), and loops.

A stop may lie on another carpet (``MotionConfig.carpets``, one carpet id per waypoint; in a
building, another room's): the move between stops on two carpets is a carry through the door,
timed like any move, during which no reader reads anything (:meth:`Motion.carpet_at` is ``None``).
"""

from __future__ import annotations

import bisect
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from roomsense.agents.runtime import SimulationError, read_tag_map
from roomsense.protocol.deployment import Carpet, Deployment, MotionConfig, ObjectConfig
from roomsense.protocol.estimators.layout import layout_of
from roomsense.protocol.geometry import CarpetFrame
from roomsense.protocol.messages import CarpetCell, TagRead

from .carpet import CarpetPhysics, ReadPhysics

Stop = tuple[float, float, float]

TEST1: tuple[Stop, ...] = (
    (41.9, 35.6, 89.90),
    (72.6, 41.9, 91.46),
    (183.7, 29.0, 90.63),
    (261.5, 27.4, 90.00),
    (255.6, 92.8, 90.21),
    (244.3, 160.7, 89.84),
    (203.5, 141.4, 90.76),
    (145.9, 147.8, 88.29),
    (46.8, 159.7, 90.62),
    (43.6, 108.6, 88.13),
)
"""The paper's Table III true positions (cm) with Table IV true orientations (degrees)."""

TEST2: tuple[Stop, ...] = tuple((166.1, 81.0, 22.5 * i) for i in range(16))
"""The paper's Table V: the stand turned in 22.5° steps about (166.1, 81)."""


def turn_between(start: float, end: float) -> float:
    """The signed short turn (degrees, in [-180, 180)) from heading ``start`` to ``end``."""
    return (end - start + 180.0) % 360.0 - 180.0


class Motion:
    """``pose_at(t)``: (x, y, heading) ``t`` seconds after the start of a route; ``carpet_at(t)``: on which carpet."""

    def __init__(self, config: MotionConfig, *, home: Stop = (0.0, 0.0, 0.0), carpet: str = "") -> None:
        self.config = config
        self.stops = self._stops(config, home)
        named = config.carpets if config.route == "waypoints" else ()
        if len(named) > len(self.stops):
            raise SimulationError(
                f"motion.carpets names {len(named)} carpets for {len(self.stops)} waypoints: give one per waypoint"
            )
        self.carpets: tuple[str, ...] = tuple(
            (named[i] if i < len(named) and named[i] else carpet) for i in range(len(self.stops))
        )
        """The carpet of each stop."""
        if config.dwell_s < 0:
            raise SimulationError(f"dwell_s must be >= 0, got {config.dwell_s}")
        if len(self.stops) > 1 and (config.speed_cm_s <= 0 or config.turn_deg_s <= 0):
            raise SimulationError(
                f"speed_cm_s and turn_deg_s must be > 0, got {config.speed_cm_s} and {config.turn_deg_s}"
            )
        # Per stop: arrival time, dwell end, and the move to the next stop.
        self._starts: list[float] = []
        self._moves: list[float] = []
        t = 0.0
        for i, (x, y, heading) in enumerate(self.stops):
            nx, ny, nh = self.stops[(i + 1) % len(self.stops)]
            if len(self.stops) == 1:
                move = 0.0
            else:
                move = max(
                    math.hypot(nx - x, ny - y) / config.speed_cm_s, abs(turn_between(heading, nh)) / config.turn_deg_s
                )
            self._starts.append(t)
            self._moves.append(move)
            t += config.dwell_s + move
        self.period = t

    @staticmethod
    def _stops(config: MotionConfig, home: Stop) -> tuple[Stop, ...]:
        if config.route == "test1":
            return TEST1
        if config.route == "test2":
            return TEST2
        if config.route == "static":
            return (tuple(config.waypoints[0]) if config.waypoints else home,)  # type: ignore[return-value]
        if not config.waypoints:
            raise SimulationError("route 'waypoints' needs at least one waypoint (x, y, heading)")
        return tuple((float(x), float(y), float(h) % 360.0) for x, y, h in config.waypoints)

    @property
    def arrivals(self) -> tuple[float, ...]:
        """When the object reaches each stop on its first lap (seconds after the start)."""
        return tuple(self._starts)

    def _leg(self, t: float) -> tuple[int, float]:
        """The stop last reached at ``t`` and how far into the move after its dwell (<= 0: still there)."""
        t %= self.period
        i = bisect.bisect_right(self._starts, t) - 1
        return i, t - self._starts[i] - self.config.dwell_s

    def carpet_at(self, t: float) -> str | None:
        """The carpet the object is on ``t`` seconds after the start; ``None`` while carried between two carpets."""
        if self.period <= 0:
            return self.carpets[0]
        i, into = self._leg(t)
        here, there = self.carpets[i], self.carpets[(i + 1) % len(self.stops)]
        if into <= 0 or here == there:
            return here
        return None if into < self._moves[i] else there

    def pose_at(self, t: float) -> Stop:
        """Where the object is ``t`` seconds after the start (the route loops)."""
        if self.period <= 0:
            x, y, h = self.stops[0]
            return x, y, h % 360.0
        i, into = self._leg(t)
        x, y, heading = self.stops[i]
        if into <= 0 or self._moves[i] <= 0:
            return x, y, heading % 360.0
        nx, ny, nh = self.stops[(i + 1) % len(self.stops)]
        f = min(1.0, into / self._moves[i])
        return x + (nx - x) * f, y + (ny - y) * f, (heading + turn_between(heading, nh) * f) % 360.0


class SimulatedObject:
    """An object following its scripted motion over carpets; ``read(reader)`` reads one of its readers now.

    Reads go through :class:`~.carpet.CarpetPhysics` of the carpet the object is on (its own, or the
    carpet its route's stop names) with the radius and probabilities of the object's ``motion``
    config (a static object at the carpet's centre when it has none), seeded by its ``seed``. Each
    read's cell names its carpet. Thread-safe: each reader's driver may call :meth:`read` from its
    own thread.
    """

    def __init__(
        self,
        deployment: Deployment,
        object_config: ObjectConfig,
        *,
        clock: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.object = object_config
        self.carpet: Carpet = deployment.carpet(object_config.carpet)
        config = object_config.motion or MotionConfig(route="static")
        frame = CarpetFrame.of(self.carpet)
        centre = frame.to_room(self.carpet.width / 2, self.carpet.height / 2)
        self.motion = Motion(config, home=(*centre, frame.rotation_deg), carpet=self.carpet.id)
        read_physics = ReadPhysics.of(config)
        known = {carpet.id: carpet for carpet in deployment.carpets}
        self._on: dict[str, _OnCarpet] = {}
        tag_map = read_tag_map(deployment)
        for i, carpet_id in enumerate(self.motion.carpets):
            if carpet_id in self._on:
                continue
            carpet = known.get(carpet_id)
            if carpet is None:
                raise SimulationError(
                    f"object {object_config.id!r}: waypoint {i + 1} lies on carpet {carpet_id!r}, which the"
                    f" deployment does not have (its carpets: {', '.join(known)}); name one of them in motion.carpets"
                )
            self._on[carpet_id] = _OnCarpet.of(carpet, read_physics, tag_map)
        self.physics = self._on[self.motion.carpets[0]].physics
        """The physics of the carpet the route starts on."""
        layout = layout_of(object_config)
        self._offsets = dict(zip(layout.reader_ids, layout.offsets, strict=True))
        self._front = math.radians(layout.front_deg)
        self._clock = clock
        self._wall = wall
        self._start = clock()
        self._rng = np.random.default_rng(config.seed)
        self._lock = threading.Lock()

    def pose(self) -> Stop:
        """The scripted pose now: room (x, y) cm and heading in degrees."""
        return self.motion.pose_at(self._clock() - self._start)

    def on_carpet(self) -> str | None:
        """The carpet the object is on now (``None`` while it is carried between carpets)."""
        return self.motion.carpet_at(self._clock() - self._start)

    def reader_position(self, reader_id: str, pose: Stop) -> tuple[float, float]:
        offset = self._offsets.get(reader_id)
        if offset is None:
            known = ", ".join(self._offsets)
            raise SimulationError(f"object {self.object.id!r} has no reader {reader_id!r} (has: {known})")
        theta = math.radians(pose[2]) - self._front
        c, s = math.cos(theta), math.sin(theta)
        return pose[0] + c * offset[0] - s * offset[1], pose[1] + s * offset[0] + c * offset[1]

    def read(self, reader_id: str) -> TagRead | None:
        """What reader ``reader_id`` reads now, or ``None`` when it reads nothing."""
        t = self._clock() - self._start
        x, y = self.reader_position(reader_id, self.motion.pose_at(t))
        carpet = self.motion.carpet_at(t)
        if carpet is None:
            return None
        on = self._on[carpet]
        with self._lock:
            tag = on.physics.read_one(x, y, self._rng)
        if tag < 0:
            return None
        return on.read(reader_id, tag, self._wall())

    def scan(self, readers: Sequence[str] | None = None) -> list[TagRead]:
        """All (or the given) readers read at one instant; readers that read nothing are absent."""
        t = self._clock() - self._start
        pose = self.motion.pose_at(t)
        carpet = self.motion.carpet_at(t)
        if carpet is None:
            return []
        on = self._on[carpet]
        ids = list(self._offsets) if readers is None else list(readers)
        points = [self.reader_position(r, pose) for r in ids]
        now = self._wall()
        with self._lock:
            tags = [on.physics.read_one(x, y, self._rng) for x, y in points]
        return [on.read(reader_id, tag, now) for reader_id, tag in zip(ids, tags, strict=True) if tag >= 0]


class _OnCarpet:
    """One carpet as a simulated object reads it: its physics, its cells (naming the carpet) and their UIDs."""

    def __init__(self, physics: CarpetPhysics, cells: list[CarpetCell], uids: dict[tuple[int, int, int, int], str]):
        self.physics = physics
        self.cells = cells
        self.uids = uids

    @classmethod
    def of(cls, carpet: Carpet, read_physics: ReadPhysics, tag_map: Mapping[str, CarpetCell]) -> _OnCarpet:
        physics = CarpetPhysics(carpet, read_physics)
        uids: dict[tuple[int, int, int, int], str] = {}
        for uid, cell in tag_map.items():
            if not cell.carpet or cell.carpet == carpet.id:
                uids[(cell.m, cell.n, cell.x, cell.y)] = uid
        table = physics.tags
        return cls(physics, [table.cell(i, carpet=carpet.id) for i in range(len(table))], uids)

    def read(self, reader_id: str, tag: int, now: float) -> TagRead:
        cell = self.cells[tag]
        return TagRead(reader=reader_id, time=now, cell=cell, uid=self.uids.get((cell.m, cell.n, cell.x, cell.y)))
