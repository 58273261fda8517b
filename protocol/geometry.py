"""Carpet geometry: tag centres (the carpet paper's eq. 1-2), the carpet→room frame, cell validation.

A carpet is ``pads_m`` x ``pads_n`` pads; each pad is a grid of ``columns`` x ``rows``
tag cells. A tag stores its pad (m, n) and its cell (x, y), all 1-based. Its centre in
the carpet frame is

    P_x = (m - 1) * SecW + (x - 1) * TraW + TraW / 2      (1)
    P_y = (n - 1) * SecH + (y - 1) * TraH + TraH / 2      (2)

with SecW/SecH the pad size and TraW/TraH the tag size. The carpet frame maps to the
room by the carpet's ``origin`` (room position of its (0, 0)) and ``axis`` (room
direction of its m/x axis); its y axis is ``axis`` turned 90° counter-clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from .deployment import Carpet
from .errors import GeometryError
from .messages import CarpetCell


class CellOutOfRange(GeometryError):
    """A (m, n, x, y) value lies outside the carpet's grid; names the value and its allowed range."""

    def __init__(self, carpet: str, field: str, value: int, high: int) -> None:
        self.carpet = carpet
        self.field = field
        self.value = value
        self.low = 1
        self.high = high
        super().__init__(f"{field}={value} is outside 1..{high} on carpet {carpet!r}")


# ---------------------------------------------------------------- eq. (1)-(2)


def tag_centre(carpet: Carpet, m: int, n: int, x: int, y: int) -> tuple[float, float]:
    """The centre of cell (x, y) of pad (m, n) in the carpet frame (eq. 1-2), in cm. No range check."""
    px = (m - 1) * carpet.pad_width + (x - 1) * carpet.tag_width + carpet.tag_width / 2
    py = (n - 1) * carpet.pad_height + (y - 1) * carpet.tag_height + carpet.tag_height / 2
    return px, py


def tag_centres(carpet: Carpet, m: np.ndarray, n: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Vectorized eq. 1-2: cell index arrays (any equal shape) → carpet-frame centres, shape ``(..., 2)``."""
    px = (np.asarray(m) - 1) * carpet.pad_width + (np.asarray(x) - 0.5) * carpet.tag_width
    py = (np.asarray(n) - 1) * carpet.pad_height + (np.asarray(y) - 0.5) * carpet.tag_height
    return np.stack([px, py], axis=-1).astype(np.float64)


# ---------------------------------------------------------------- validation


def check_cell(carpet: Carpet, m: int, n: int, x: int, y: int) -> bool:
    """Validate a cell against the carpet's grid; return whether the layout puts a tag there.

    A value outside the grid raises :class:`CellOutOfRange`. A cell inside the grid
    where the layout has no tag is accepted (a tag may have been moved, or a layout
    file may be out of date): the caller flags the pose ``"untagged-cell"``.
    """
    for field, value, high in (
        ("m", m, carpet.pads_m),
        ("n", n, carpet.pads_n),
        ("x", x, carpet.columns),
        ("y", y, carpet.rows),
    ):
        if not 1 <= value <= high:
            raise CellOutOfRange(carpet.id, field, value, high)
    return carpet.layout_of(m, n).has_tag(x, y)


# ---------------------------------------------------------------- carpet ↔ room


@dataclass(frozen=True, slots=True)
class CarpetFrame:
    """The rigid transform between a carpet's frame and the room frame (cm, degrees CCW)."""

    origin_x: float
    origin_y: float
    cos: float
    sin: float

    @classmethod
    def of(cls, carpet: Carpet) -> CarpetFrame:
        return _frame(carpet.origin, carpet.axis)

    @property
    def rotation_deg(self) -> float:
        """The room angle of the carpet's x axis."""
        return math.degrees(math.atan2(self.sin, self.cos)) % 360.0

    def to_room(self, px: float, py: float) -> tuple[float, float]:
        return (
            self.origin_x + self.cos * px - self.sin * py,
            self.origin_y + self.sin * px + self.cos * py,
        )

    def to_carpet(self, x: float, y: float) -> tuple[float, float]:
        dx, dy = x - self.origin_x, y - self.origin_y
        return self.cos * dx + self.sin * dy, -self.sin * dx + self.cos * dy

    def heading_to_room(self, heading: float) -> float:
        return (heading + self.rotation_deg) % 360.0

    def heading_to_carpet(self, heading: float) -> float:
        return (heading - self.rotation_deg) % 360.0

    def points_to_room(self, points: np.ndarray) -> np.ndarray:
        """Vectorized :meth:`to_room` over an array of shape ``(..., 2)``."""
        points = np.asarray(points, dtype=np.float64)
        out = np.empty_like(points)
        out[..., 0] = self.origin_x + self.cos * points[..., 0] - self.sin * points[..., 1]
        out[..., 1] = self.origin_y + self.sin * points[..., 0] + self.cos * points[..., 1]
        return out

    def points_to_carpet(self, points: np.ndarray) -> np.ndarray:
        """Vectorized :meth:`to_carpet` over an array of shape ``(..., 2)``."""
        points = np.asarray(points, dtype=np.float64)
        dx = points[..., 0] - self.origin_x
        dy = points[..., 1] - self.origin_y
        return np.stack([self.cos * dx + self.sin * dy, -self.sin * dx + self.cos * dy], axis=-1)


@cache
def _frame(origin: tuple[float, float], axis: tuple[float, float]) -> CarpetFrame:
    length = math.hypot(*axis)
    if length < 1e-12:
        raise GeometryError(f"carpet axis {axis} is not a direction")
    return CarpetFrame(float(origin[0]), float(origin[1]), axis[0] / length, axis[1] / length)


def cell_centre(carpet: Carpet, cell: CarpetCell) -> tuple[float, float]:
    """The room position of a validated cell's centre."""
    check_cell(carpet, cell.m, cell.n, cell.x, cell.y)
    return CarpetFrame.of(carpet).to_room(*tag_centre(carpet, cell.m, cell.n, cell.x, cell.y))


# ---------------------------------------------------------------- the tags of a carpet


@dataclass(frozen=True, slots=True, eq=False)
class TagTable:
    """Every tagged cell of a carpet: indices ``cells`` (K, 4: m, n, x, y) and centres (K, 2)."""

    carpet_id: str
    cells: np.ndarray
    carpet_xy: np.ndarray
    room_xy: np.ndarray

    def __len__(self) -> int:
        return len(self.cells)

    def cell(self, index: int, carpet: str = "") -> CarpetCell:
        m, n, x, y = (int(v) for v in self.cells[index])
        return CarpetCell(m, n, x, y, carpet=carpet)


def tag_table(carpet: Carpet) -> TagTable:
    """All cells of ``carpet`` where its layout puts a tag (cached per carpet)."""
    return _tag_table(carpet)


@cache
def _tag_table(carpet: Carpet) -> TagTable:
    cells = [
        (m, n, x, y)
        for m in range(1, carpet.pads_m + 1)
        for n in range(1, carpet.pads_n + 1)
        for x in range(1, carpet.columns + 1)
        for y in range(1, carpet.rows + 1)
        if carpet.layout_of(m, n).has_tag(x, y)
    ]
    array = np.array(cells, dtype=np.int64).reshape(-1, 4)
    centres = tag_centres(carpet, array[:, 0], array[:, 1], array[:, 2], array[:, 3])
    array.setflags(write=False)
    centres.setflags(write=False)
    room = CarpetFrame.of(carpet).points_to_room(centres)
    room.setflags(write=False)
    return TagTable(carpet.id, array, centres, room)


def nearest_tag(carpet: Carpet, x: float, y: float) -> tuple[CarpetCell, float]:
    """The tagged cell whose centre is nearest to room point (x, y), and its distance in cm."""
    table = tag_table(carpet)
    if not len(table):
        raise GeometryError(f"carpet {carpet.id!r} has no tagged cells")
    d2 = (table.room_xy[:, 0] - x) ** 2 + (table.room_xy[:, 1] - y) ** 2
    index = int(np.argmin(d2))
    return table.cell(index, carpet=carpet.id), math.sqrt(float(d2[index]))


# ---------------------------------------------------------------- quantization


@dataclass(frozen=True, slots=True)
class Quantization:
    """How far a reader may be from the tag it reads, from the tag layout alone.

    ``sigma`` is the per-axis standard deviation of (reader − tag centre) for a reader
    uniformly placed over the area each tag covers (area / 12 per axis, as for a
    square cell); ``bound`` is the largest distance from a point of a pad to its
    nearest tag (the covering radius of the layout).
    """

    sigma: float
    bound: float


def quantization(carpet: Carpet) -> Quantization:
    """The read quantization of a carpet's default layout (see :class:`Quantization`)."""
    return _quantization(carpet.tag_width, carpet.tag_height, carpet.layout.pattern)


@cache
def _quantization(tag_width: float, tag_height: float, pattern: str) -> Quantization:
    if pattern == "checkerboard":
        # Tags form a centred rectangular lattice with steps (±TraW, ±TraH): each covers
        # two cells, and the deepest hole is the circumcentre of a Delaunay triangle.
        area = 2 * tag_width * tag_height
        bound = (tag_width**2 + tag_height**2) / (2 * max(tag_width, tag_height))
    else:
        area = tag_width * tag_height
        bound = math.hypot(tag_width, tag_height) / 2
    return Quantization(sigma=math.sqrt(area / 12), bound=bound)
