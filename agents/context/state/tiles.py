"""The floors' occupied tiles: which player stands on which tile, from floor events and occupancy snapshots."""

from __future__ import annotations

from typing import Any

from roomsense.protocol.messages import FloorEvent, Occupancy, PlayerEntered, PlayerLeft

TileKey = tuple[str, int]
"""(floor, tile)."""


class FloorTiles:
    """:attr:`tiles` (floor, tile) → (player, tag) and :attr:`players` player → (floor, tile), kept consistent."""

    def __init__(self, changed: set[str]) -> None:
        self.tiles: dict[TileKey, tuple[str, str]] = {}
        self.players: dict[str, TileKey] = {}
        self._changed = changed

    def apply_event(self, event: FloorEvent) -> None:
        """A player stepped onto a tile (off the one they were on) or off one."""
        key = (event.floor, event.tile)
        if isinstance(event, PlayerEntered):
            previous = self.players.get(event.object)
            if previous is not None and self.tiles.get(previous, ("",))[0] == event.object:
                del self.tiles[previous]
            self.tiles[key] = (event.object, event.tag)
            self.players[event.object] = key
        elif isinstance(event, PlayerLeft):
            if self.tiles.get(key, ("",))[0] == event.object:
                del self.tiles[key]
            if self.players.get(event.object) == key:
                del self.players[event.object]
        self._changed.add("on-tile")

    def apply_occupancy(self, occupancy: Occupancy) -> None:
        """A floor's full snapshot replaces what was known of that floor."""
        floor = occupancy.floor
        for key in [key for key in self.tiles if key[0] == floor]:
            player = self.tiles.pop(key)[0]
            if self.players.get(player) == key:
                del self.players[player]
        for tile in occupancy.tiles:
            self.tiles[(floor, tile.tile)] = (tile.player, tile.tag)
            self.players[tile.player] = (floor, tile.tile)
        self._changed.add("on-tile")

    def view(self) -> list[dict[str, Any]]:
        """The occupied tiles, by floor and tile, as JSON-ready dicts."""
        return [
            {"floor": floor, "tile": tile, "player": player, "tag": tag}
            for (floor, tile), (player, tag) in sorted(self.tiles.items())
        ]
