"""Deployment config of interactive floors (E-Playground): tiles and master circuits."""

from __future__ import annotations

from ..configbase import ConfigStruct, Point


class MasterConfig(ConfigStruct):
    """One master circuit: a serial URL and the tile addresses it polls."""

    id: str
    spec: str
    tiles: tuple[int, ...]
    baud: int = 38400


class FloorConfig(ConfigStruct):
    """A floor of ``tiles`` tiles laid out ``columns`` wide, numbered 1..N row by row."""

    id: str
    tiles: int
    columns: int
    tile_width: float = 50.0
    tile_height: float = 50.0
    origin: Point = (0.0, 0.0)
    w: int = 13
    baud: int = 38400
    spi_bps: float = 2_000_000.0
    air_bps: float = 2_000_000.0
    t_reader_ms: float = 100.0
    masters: tuple[MasterConfig, ...] = ()
    students_db: str = "sqlite:///var/students.sqlite3"
