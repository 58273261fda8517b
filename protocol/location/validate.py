"""Checks of a deployment's ``[[tag_grids]]`` and ``[[terminals]]`` that the struct types cannot express."""

from __future__ import annotations

from collections.abc import Sequence

from roomsense.protocol.errors import ConfigError, KeyExprError
from roomsense.protocol.keys import check_chunk

from .config import TagGridConfig, TerminalConfig

RESERVED_TERMINAL_IDS = frozenset({"estimate"})
"""``<prefix>/location/estimate`` is the location server's queryable."""


def validate_location(grids: Sequence[TagGridConfig], terminals: Sequence[TerminalConfig], *, source: str = "") -> None:
    """Raise :class:`ConfigError` with the path of the first bad field (``$.terminals[1].grid``)."""

    def fail(path: str, message: str) -> None:
        raise ConfigError(message, source=source, path=path)

    grid_ids: set[str] = set()
    for i, grid in enumerate(grids):
        at = f"$.tag_grids[{i}]"
        if grid.id in grid_ids:
            fail(f"{at}.id", f"duplicate id {grid.id!r}")
        grid_ids.add(grid.id)
        if grid.spacing <= 0:
            fail(f"{at}.spacing", f"must be > 0, got {grid.spacing}")
        if grid.length < 0 or grid.width < 0:
            fail(f"{at}.length", f"length and width must be >= 0, got {grid.length} x {grid.width}")
        if grid.path_loss.exponent <= 0 or grid.path_loss.d0_m <= 0 or grid.path_loss.min_distance_m <= 0:
            fail(f"{at}.path_loss", "exponent, d0_m and min_distance_m must be > 0")
    seen: set[str] = set()
    for i, terminal in enumerate(terminals):
        at = f"$.terminals[{i}]"
        try:
            check_chunk(terminal.id, "terminal id")
        except KeyExprError as exc:
            fail(f"{at}.id", str(exc))
        if terminal.id in RESERVED_TERMINAL_IDS:
            fail(f"{at}.id", f"{terminal.id!r} is reserved (the location server's queryable)")
        if terminal.id in seen:
            fail(f"{at}.id", f"duplicate id {terminal.id!r}")
        seen.add(terminal.id)
        if terminal.grid and terminal.grid not in grid_ids:
            known = ", ".join(sorted(grid_ids)) or "none"
            fail(f"{at}.grid", f"no tag grid {terminal.grid!r} (known: {known})")
        sim = terminal.sim
        if sim.read_range_cm <= 0 or sim.scan_hz <= 0 or sim.speed_cm_s < 0:
            fail(f"{at}.sim", "read_range_cm and scan_hz must be > 0, speed_cm_s >= 0")
        if not 0 <= sim.doi < 1 or not 0 <= sim.miss <= 1 or sim.fading_var_db < 0:
            fail(f"{at}.sim", f"need 0 <= doi < 1, 0 <= miss <= 1, fading_var_db >= 0 (got {sim})")
