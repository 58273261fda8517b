"""Deployment config of interactive floors (E-Playground): tiles, master circuits, students, simulation."""

from __future__ import annotations

from collections.abc import Callable

import msgspec

from roomsense.protocol.configbase import ConfigStruct, Point
from roomsense.protocol.keys import check_chunk

from .frame import MIN_W, normalize_tag
from .latency import T_PC_SERIAL_COMM_MS, LatencyModel


class MasterConfig(ConfigStruct, frozen=True):
    """One master circuit: its device spec and the tile addresses it polls.

    ``spec`` is a master spec (``master:///dev/ttyUSB0``, ``master:socket://host:port``)
    or ``sim://`` for a simulated master the floor agent starts itself on a pty.
    """

    id: str
    spec: str
    tiles: tuple[int, ...]
    baud: int = 38400


class StudentConfig(ConfigStruct, frozen=True):
    """A child and the tag(s) it wears (one per foot band). ``id`` is the player id in events."""

    id: str
    name: str
    tags: tuple[str, ...]
    class_name: str = msgspec.field(default="", name="class")


class FloorSimConfig(ConfigStruct, frozen=True):
    """How ``sim://`` masters behave: the paper's error rate and children walking about.

    Every student walks: after ``step_s`` (± half of it) on a tile it steps to a
    free neighbouring tile; with probability ``jump`` a step is a jump that
    keeps the tag off the floor for ``jump_s``. ``error_rate`` is the share of
    polls answered with a wireless error frame (the paper measured 11.08 %);
    ``garble_rate`` and ``silence_rate`` inject corrupt replies and missing ones.
    """

    seed: int = 0
    error_rate: float = 0.1108
    garble_rate: float = 0.0
    silence_rate: float = 0.0
    step_s: float = 1.5
    jump: float = 0.05
    jump_s: float = 0.3
    pc_overhead_ms: float = T_PC_SERIAL_COMM_MS


class FloorConfig(ConfigStruct, frozen=True):
    """A floor of ``tiles`` tiles laid out ``columns`` wide, numbered 1..N row by row.

    ``cycle_ms`` is the scan period (0: the reader's decode time ``t_reader_ms``,
    the paper's reference model: each tile scanned once per decode time);
    ``leave_after_cycles`` is the hysteresis: a player leaves a tile after that
    many fresh cycles without its tag; ``timeout_ms`` bounds one poll (0: four
    times the model's ``T_scan-one-tile-mod``). ``unknown_tags`` says what a tag
    missing from the student registry becomes: a player ``tag-<ID>`` or nothing.
    ``students_db`` is the student registry, relative to the deployment's folder.
    """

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
    t_pc_ms: float = T_PC_SERIAL_COMM_MS
    cycle_ms: float = 0.0
    leave_after_cycles: int = 3
    timeout_ms: float = 0.0
    unknown_tags: str = "track"
    students: tuple[StudentConfig, ...] = ()
    sim: FloorSimConfig = FloorSimConfig()

    @property
    def rows(self) -> int:
        return -(-self.tiles // self.columns)

    def model(self, baud: int | None = None) -> LatencyModel:
        """The latency model of this floor (a master's own ``baud`` may differ from the floor's)."""
        return LatencyModel(
            baud=float(baud or self.baud),
            spi_bps=self.spi_bps,
            air_bps=self.air_bps,
            w=self.w,
            t_pc_ms=self.t_pc_ms,
            t_reader_ms=self.t_reader_ms,
        )

    @property
    def period_s(self) -> float:
        return (self.cycle_ms or self.t_reader_ms) / 1000.0

    def poll_timeout_s(self, baud: int | None = None) -> float:
        if self.timeout_ms > 0:
            return self.timeout_ms / 1000.0
        return max(0.02, 4 * self.model(baud).t_scan_one_tile_mod / 1000.0)

    def tile_cell(self, tile: int) -> tuple[int, int]:
        """``(column, row)`` of a tile, both 0-based."""
        return (tile - 1) % self.columns, (tile - 1) // self.columns

    def tile_centre(self, tile: int) -> Point:
        column, row = self.tile_cell(tile)
        return (
            self.origin[0] + (column + 0.5) * self.tile_width,
            self.origin[1] + (row + 0.5) * self.tile_height,
        )


def validate_floor(floor: FloorConfig, at: str, fail: Callable[[str, str], None]) -> None:
    """Check a floor's numbers, masters and students; ``fail(path, message)`` reports the first problem."""
    try:
        check_chunk(floor.id, "floor id")
    except ValueError as exc:
        fail(f"{at}.id", str(exc))
    if not 1 <= floor.tiles <= 255:
        fail(f"{at}.tiles", f"must be 1..255 (one address byte), got {floor.tiles}")
    if floor.columns < 1:
        fail(f"{at}.columns", f"must be >= 1, got {floor.columns}")
    if floor.w < MIN_W:
        fail(f"{at}.w", f"must be >= {MIN_W} (tile echo + 10 hex ID digits + 2 checksum digits), got {floor.w}")
    for name in ("baud", "spi_bps", "air_bps", "t_reader_ms", "tile_width", "tile_height"):
        if getattr(floor, name) <= 0:
            fail(f"{at}.{name}", f"must be > 0, got {getattr(floor, name)}")
    if floor.leave_after_cycles < 1:
        fail(f"{at}.leave_after_cycles", f"must be >= 1, got {floor.leave_after_cycles}")
    if floor.unknown_tags not in ("track", "ignore"):
        fail(f"{at}.unknown_tags", f"must be 'track' or 'ignore', got {floor.unknown_tags!r}")
    for name in ("error_rate", "garble_rate", "silence_rate", "jump"):
        value = getattr(floor.sim, name)
        if not 0.0 <= value <= 1.0:
            fail(f"{at}.sim.{name}", f"must be a probability in [0, 1], got {value}")
    owner: dict[int, str] = {}
    master_ids: set[str] = set()
    for j, master in enumerate(floor.masters):
        where = f"{at}.masters[{j}]"
        if master.id in master_ids:
            fail(f"{where}.id", f"duplicate master id {master.id!r}")
        master_ids.add(master.id)
        if not master.tiles:
            fail(f"{where}.tiles", "a master polls at least one tile")
        for tile in master.tiles:
            if not 1 <= tile <= floor.tiles:
                fail(f"{where}.tiles", f"tile {tile} is outside the floor's 1..{floor.tiles}")
            if tile in owner:
                fail(f"{where}.tiles", f"tile {tile} is already polled by master {owner[tile]!r}")
            owner[tile] = master.id
    student_ids: set[str] = set()
    tags: dict[str, str] = {}
    for j, student in enumerate(floor.students):
        where = f"{at}.students[{j}]"
        if student.id in student_ids:
            fail(f"{where}.id", f"duplicate student id {student.id!r}")
        student_ids.add(student.id)
        if not student.tags:
            fail(f"{where}.tags", "a student wears at least one tag")
        for tag in student.tags:
            try:
                normal = normalize_tag(tag)
            except ValueError as exc:
                fail(f"{where}.tags", str(exc))
                continue
            if normal in tags:
                fail(f"{where}.tags", f"tag {normal} is already worn by {tags[normal]!r}")
            tags[normal] = student.id
