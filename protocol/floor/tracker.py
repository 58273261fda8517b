"""Who stands where: turns each scan cycle's tile readings into entered/left transitions.

Rules, in the order they apply:

* An error reading says nothing about its tile: players on it are neither
  confirmed nor counted as missing, and an error never becomes a player.
* A reading that repeats the tile's last counted reading within the reader's
  decode time (``T_reader``) is a duplicate: the slave had no new reading to
  give, so it cannot count as a fresh observation (it does not advance the
  hysteresis counter).
* A tag read on another tile than the one it is on has moved: it leaves the
  old tile at once and enters the new one (one ``left`` and one ``entered``).
* A tag not read on its tile leaves only after ``leave_after`` consecutive
  fresh cycles without it, so a wireless error or a jump does not produce
  ``left`` + ``entered``.
* A tag read on two tiles in one cycle stays where it is if that is one of
  them, else goes to the lowest tile number (counted in ``conflicts``).

Within one cycle every ``left`` comes before any ``entered``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Literal

from .frame import TileReading

_EPSILON_S = 1e-3
"""Readings one decode time apart (to within a millisecond of scheduling jitter) are fresh."""


@dataclass(frozen=True, slots=True)
class Transition:
    kind: Literal["entered", "left"]
    player: str
    tile: int
    tag: str


@dataclass(slots=True)
class _Presence:
    tile: int
    player: str
    missing: int = 0


@dataclass(slots=True)
class TrackerStats:
    cycles: int = 0
    readings: int = 0
    errors: int = 0
    duplicates: int = 0
    conflicts: int = 0
    unknown_tags: int = 0
    unknown: set[str] = field(default_factory=set)


class OccupancyTracker:
    """The floor's state machine; pure (no clock of its own: callers pass ``now``)."""

    def __init__(
        self,
        player_of: Callable[[str], str | None],
        *,
        leave_after: int = 3,
        decode_time_s: float = 0.1,
    ) -> None:
        if leave_after < 1:
            raise ValueError(f"leave_after must be >= 1 cycle, got {leave_after}")
        self._player_of = player_of
        self.leave_after = leave_after
        self.decode_time_s = decode_time_s
        self._present: dict[str, _Presence] = {}
        self._last: dict[int, tuple[float, str | None]] = {}
        self.stats = TrackerStats()

    def occupancy(self) -> list[tuple[int, str, str]]:
        """``(tile, player, tag)`` for every tag currently on the floor, by tile then tag."""
        return sorted((p.tile, p.player, tag) for tag, p in self._present.items())

    def tile_of(self, tag: str) -> int | None:
        presence = self._present.get(tag)
        return presence.tile if presence else None

    def update(self, readings: Iterable[TileReading], now: float) -> list[Transition]:
        """Apply one cycle's readings (one per polled tile) taken at ``now`` (seconds)."""
        stats = self.stats
        stats.cycles += 1
        fresh_tiles: set[int] = set()
        seen: dict[str, list[int]] = {}
        for reading in readings:
            stats.readings += 1
            if reading.is_error:
                stats.errors += 1
                continue
            if self._is_duplicate(reading, now):
                stats.duplicates += 1
            else:
                fresh_tiles.add(reading.tile)
                self._last[reading.tile] = (now, reading.tag)
            if reading.tag is not None:
                seen.setdefault(reading.tag, []).append(reading.tile)

        left: list[Transition] = []
        entered: list[Transition] = []
        for tag, presence in list(self._present.items()):
            if tag in seen:
                continue
            if presence.tile in fresh_tiles:
                presence.missing += 1
                if presence.missing >= self.leave_after:
                    del self._present[tag]
                    left.append(Transition("left", presence.player, presence.tile, tag))

        for tag, tiles in seen.items():
            current = self._present.get(tag)
            tile = self._choose_tile(tiles, current)
            if current is not None and current.tile == tile:
                current.missing = 0
                continue
            player = current.player if current is not None else self._player_of(tag)
            if player is None:
                if tag not in stats.unknown:
                    stats.unknown.add(tag)
                stats.unknown_tags += 1
                continue
            if current is not None:
                left.append(Transition("left", current.player, current.tile, tag))
            self._present[tag] = _Presence(tile, player)
            entered.append(Transition("entered", player, tile, tag))
        return left + entered

    def forget(self, tag: str) -> Transition | None:
        """Drop a tag from the floor at once (its registry entry was removed)."""
        presence = self._present.pop(tag, None)
        return Transition("left", presence.player, presence.tile, tag) if presence else None

    def _is_duplicate(self, reading: TileReading, now: float) -> bool:
        last = self._last.get(reading.tile)
        return last is not None and last[1] == reading.tag and now - last[0] < self.decode_time_s - _EPSILON_S

    def _choose_tile(self, tiles: list[int], presence: _Presence | None) -> int:
        if len(tiles) == 1:
            return tiles[0]
        self.stats.conflicts += 1
        if presence is not None and presence.tile in tiles:
            return presence.tile
        return min(tiles)
