"""The room's extent: where a pose may lie, from what the deployment lays out, plus a margin.

The bounds are one rectangle in room coordinates (cm): the smallest that holds every carpet (its
four corners taken to the room by its origin and axis), every floor (its tiles from its origin),
every tag grid (``length`` x ``width`` from its origin) and every zone polygon, grown by
``[validation] bounds_margin_cm`` on each side. A deployment that lays out none of these has no
bounds of its own: any finite coordinate within the protocol's limits passes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from roomsense.protocol.deployment import Deployment
from roomsense.protocol.geometry import CarpetFrame


@dataclass(frozen=True, slots=True)
class RoomBounds:
    """``x_min <= x <= x_max`` and ``y_min <= y <= y_max``, in room cm (infinite without a layout)."""

    x_min: float = -math.inf
    x_max: float = math.inf
    y_min: float = -math.inf
    y_max: float = math.inf

    @classmethod
    def of(cls, deployment: Deployment) -> RoomBounds:
        points = list(_layout_points(deployment))
        if not points:
            return cls()
        margin = deployment.validation.bounds_margin_cm
        xs = [x for x, _ in points]
        ys = [y for _, y in points]
        return cls(min(xs) - margin, max(xs) + margin, min(ys) - margin, max(ys) + margin)

    @property
    def bounded(self) -> bool:
        return math.isfinite(self.x_min)

    def contains(self, x: float, y: float) -> bool:
        return self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max

    def describe(self) -> str:
        if not self.bounded:
            return "anywhere (the deployment lays out no carpet, floor, tag grid or zone)"
        return f"x in [{self.x_min:g}, {self.x_max:g}], y in [{self.y_min:g}, {self.y_max:g}] cm"


def _layout_points(deployment: Deployment) -> Iterable[tuple[float, float]]:
    for carpet in deployment.carpets:
        frame = CarpetFrame.of(carpet)
        for px, py in ((0.0, 0.0), (carpet.width, 0.0), (0.0, carpet.height), (carpet.width, carpet.height)):
            yield frame.to_room(px, py)
    for floor in deployment.floors:
        x0, y0 = floor.origin
        yield x0, y0
        yield x0 + floor.columns * floor.tile_width, y0 + floor.rows * floor.tile_height
    for grid in deployment.tag_grids:
        x0, y0 = grid.origin
        yield x0, y0
        yield x0 + grid.length, y0 + grid.width
    for zone in deployment.zones:
        yield from zone.polygon
