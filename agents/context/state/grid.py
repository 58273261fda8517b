"""A bucket grid for neighbour search: each update touches four cells, whatever the number of objects."""

from __future__ import annotations

import math
from collections.abc import Iterator


class BucketGrid:
    """Ids bucketed by square cells of side ``2 * reach``.

    A disc of radius ``reach`` around a point lies inside the 2 x 2 block of
    cells nearest to that point, so :meth:`around` visits four cells only.
    """

    def __init__(self, reach: float) -> None:
        if reach <= 0:
            raise ValueError(f"grid reach must be > 0, got {reach}")
        self.reach = reach
        self.cell = 2.0 * reach
        self._cells: dict[tuple[int, int], set[str]] = {}
        self._where: dict[str, tuple[int, int]] = {}

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        return (math.floor(x / self.cell), math.floor(y / self.cell))

    def move(self, item: str, x: float, y: float) -> None:
        cell = self.cell_of(x, y)
        old = self._where.get(item)
        if old == cell:
            return
        if old is not None:
            bucket = self._cells[old]
            bucket.discard(item)
            if not bucket:
                del self._cells[old]
        self._cells.setdefault(cell, set()).add(item)
        self._where[item] = cell

    def remove(self, item: str) -> None:
        old = self._where.pop(item, None)
        if old is not None:
            bucket = self._cells[old]
            bucket.discard(item)
            if not bucket:
                del self._cells[old]

    def around(self, x: float, y: float) -> Iterator[str]:
        """Every id that may lie within ``reach`` of the point (and some farther ones)."""
        fx, fy = x / self.cell, y / self.cell
        i, j = math.floor(fx), math.floor(fy)
        di = -1 if fx - i < 0.5 else 1
        dj = -1 if fy - j < 0.5 else 1
        cells = self._cells
        for key in ((i, j), (i + di, j), (i, j + dj), (i + di, j + dj)):
            bucket = cells.get(key)
            if bucket:
                yield from bucket

    def __contains__(self, item: str) -> bool:
        return item in self._where

    def __len__(self) -> int:
        return len(self._where)
