"""The tag-position repository: reference tag id -> its coordinates in the room (cm)."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from .config import TagGridConfig
from .errors import RepositoryError


def grid_tag_id(prefix: str, row: int, column: int) -> str:
    """The id of the tag at 1-based ``row`` (along y) and ``column`` (along x)."""
    return f"{prefix}{row}-{column}"


def grid_positions(grid: TagGridConfig) -> dict[str, tuple[float, float]]:
    """Every tag of a generated grid: ``spacing`` apart from ``origin``, covering ``length`` x ``width``."""
    if grid.spacing <= 0 or grid.length < 0 or grid.width < 0:
        raise RepositoryError(
            f"tag grid {grid.id!r}: spacing must be > 0 and length, width >= 0 "
            f"(got spacing={grid.spacing}, length={grid.length}, width={grid.width})"
        )
    columns = math.floor(grid.length / grid.spacing + 1e-9) + 1
    rows = math.floor(grid.width / grid.spacing + 1e-9) + 1
    ox, oy = grid.origin
    return {
        grid_tag_id(grid.prefix, row, column): (ox + (column - 1) * grid.spacing, oy + (row - 1) * grid.spacing)
        for row in range(1, rows + 1)
        for column in range(1, columns + 1)
    }


def parse_tag_csv(text: str, *, source: str = "<csv>") -> dict[str, tuple[float, float]]:
    """Rows ``tag,x,y`` (cm); a header row ``tag,x,y`` and ``#`` comments are skipped."""
    positions: dict[str, tuple[float, float]] = {}
    for line_no, row in enumerate(csv.reader(io.StringIO(text)), 1):
        if not row or not row[0].strip() or row[0].lstrip().startswith("#") or row[0].strip() == "tag":
            continue
        if len(row) != 3:
            raise RepositoryError(f"{source}: line {line_no}: expected tag,x,y, got {len(row)} fields")
        tag = row[0].strip()
        try:
            x, y = float(row[1]), float(row[2])
        except ValueError:
            raise RepositoryError(f"{source}: line {line_no}: x and y must be numbers, got {row[1:]!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise RepositoryError(f"{source}: line {line_no}: x and y must be finite, got {row[1:]!r}")
        if tag in positions:
            raise RepositoryError(f"{source}: line {line_no}: duplicate tag {tag!r}")
        positions[tag] = (x, y)
    return positions


@dataclass(frozen=True)
class TagRepository:
    """Reference tags and their positions; ``grid_of`` says which grid each tag belongs to."""

    positions: Mapping[str, tuple[float, float]]
    grid_of: Mapping[str, str] = field(default_factory=dict)

    @classmethod
    def from_grids(cls, grids: Iterable[tuple[TagGridConfig, str | None]]) -> TagRepository:
        """Merge grids, each with its CSV text (``None`` for a generated grid); tag ids must be unique."""
        positions: dict[str, tuple[float, float]] = {}
        grid_of: dict[str, str] = {}
        for grid, csv_text in grids:
            tags = grid_positions(grid) if csv_text is None else parse_tag_csv(csv_text, source=grid.file or grid.id)
            for tag, xy in tags.items():
                if tag in positions:
                    raise RepositoryError(f"tag {tag!r} of grid {grid.id!r} is already in grid {grid_of[tag]!r}")
                positions[tag] = xy
                grid_of[tag] = grid.id
        return cls(positions, grid_of)

    def __len__(self) -> int:
        return len(self.positions)

    def __contains__(self, tag: object) -> bool:
        return tag in self.positions

    def position(self, tag: str) -> tuple[float, float]:
        try:
            return self.positions[tag]
        except KeyError:
            raise RepositoryError(f"tag {tag!r} is not in the repository") from None

    def tags_of(self, grid_id: str) -> list[str]:
        return [tag for tag, owner in self.grid_of.items() if owner == grid_id]

    def arrays(self, grid_id: str | None = None) -> tuple[list[str], npt.NDArray[np.float64]]:
        """Tag ids and an ``(n, 2)`` array of their positions (one grid's, or all)."""
        ids = list(self.positions) if grid_id is None else self.tags_of(grid_id)
        xy = np.array([self.positions[t] for t in ids], dtype=float).reshape(-1, 2)
        return ids, xy
