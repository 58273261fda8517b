"""Zone polygons and a grid index that finds the zones near a point in constant time.

Zone membership uses an uncertainty circle of radius ``r = k * sigma_xy``
around the pose: :meth:`ZoneShape.circle_inside` holds when the whole circle
lies in the polygon, :meth:`ZoneShape.circle_outside` when none of it does.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

Point = tuple[float, float]


@dataclass(frozen=True)
class ZoneShape:
    """A simple polygon (convex or not) in room centimetres."""

    id: str
    polygon: tuple[Point, ...]
    kind: str = ""
    _edges: tuple[tuple[float, float, float, float, float], ...] = field(init=False, repr=False, compare=False)
    bbox: tuple[float, float, float, float] = field(init=False, compare=False)
    centroid: Point = field(init=False, compare=False)

    def __post_init__(self) -> None:
        pts = self.polygon
        edges = []
        for (x1, y1), (x2, y2) in zip(pts, pts[1:] + pts[:1], strict=True):
            dx, dy = x2 - x1, y2 - y1
            edges.append((x1, y1, dx, dy, dx * dx + dy * dy))
        object.__setattr__(self, "_edges", tuple(edges))
        xs = [p[0] for p in pts]
        ys = [p[1] for p in pts]
        object.__setattr__(self, "bbox", (min(xs), min(ys), max(xs), max(ys)))
        object.__setattr__(self, "centroid", _centroid(pts))

    def contains(self, x: float, y: float) -> bool:
        """Even-odd point-in-polygon test (a point on an edge may fall either way)."""
        inside = False
        for x1, y1, dx, dy, _ in self._edges:
            y2 = y1 + dy
            if (y1 > y) != (y2 > y) and x < x1 + dx * (y - y1) / dy:
                inside = not inside
        return inside

    def edge_distance(self, x: float, y: float) -> float:
        """Distance from the point to the nearest edge."""
        best = math.inf
        for x1, y1, dx, dy, length2 in self._edges:
            px, py = x - x1, y - y1
            t = (px * dx + py * dy) / length2 if length2 > 0 else 0.0
            t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            ex, ey = px - t * dx, py - t * dy
            d2 = ex * ex + ey * ey
            if d2 < best:
                best = d2
        return math.sqrt(best)

    def circle_inside(self, x: float, y: float, radius: float) -> bool:
        x0, y0, x1, y1 = self.bbox
        if x - radius < x0 or x + radius > x1 or y - radius < y0 or y + radius > y1:
            return False
        return self.contains(x, y) and (radius <= 0.0 or self.edge_distance(x, y) >= radius)

    def circle_outside(self, x: float, y: float, radius: float) -> bool:
        x0, y0, x1, y1 = self.bbox
        if x + radius < x0 or x - radius > x1 or y + radius < y0 or y - radius > y1:
            return True
        return not self.contains(x, y) and self.edge_distance(x, y) >= radius


def _centroid(pts: Sequence[Point]) -> Point:
    area = cx = cy = 0.0
    for (x1, y1), (x2, y2) in zip(pts, [*pts[1:], pts[0]], strict=True):
        cross = x1 * y2 - x2 * y1
        area += cross
        cx += (x1 + x2) * cross
        cy += (y1 + y2) * cross
    if abs(area) < 1e-12:
        return (sum(p[0] for p in pts) / len(pts), sum(p[1] for p in pts) / len(pts))
    return (cx / (3.0 * area), cy / (3.0 * area))


class ZoneIndex:
    """Uniform grid over the zones' bounding boxes: cell → the zones whose box overlaps it.

    A circle can only be inside a zone whose bounding box holds its centre, so
    the candidates for entering are the zones listed in the centre's cell.
    """

    def __init__(self, zones: Iterable[ZoneShape], cell_cm: float = 50.0) -> None:
        self.zones: dict[str, ZoneShape] = {zone.id: zone for zone in zones}
        self.cell = cell_cm
        self._cells: dict[tuple[int, int], tuple[ZoneShape, ...]] = {}
        grid: dict[tuple[int, int], list[ZoneShape]] = {}
        for zone in self.zones.values():
            x0, y0, x1, y1 = zone.bbox
            for i in range(math.floor(x0 / cell_cm), math.floor(x1 / cell_cm) + 1):
                for j in range(math.floor(y0 / cell_cm), math.floor(y1 / cell_cm) + 1):
                    grid.setdefault((i, j), []).append(zone)
        self._cells = {key: tuple(value) for key, value in grid.items()}

    def candidates(self, x: float, y: float) -> tuple[ZoneShape, ...]:
        return self._cells.get((math.floor(x / self.cell), math.floor(y / self.cell)), ())

    def __len__(self) -> int:
        return len(self.zones)
