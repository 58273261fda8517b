"""Per-child questions answered from a floor's event stream: which tiles, how often, how long."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from roomsense.protocol.messages import PlayerEntered, PlayerLeft


@dataclass(slots=True)
class TileVisits:
    """One player's visits: ``visits[tile]`` entries, ``seconds[tile]`` on it, the tiles in first-visit order."""

    player: str
    visits: dict[int, int] = field(default_factory=dict)
    seconds: dict[int, float] = field(default_factory=dict)
    order: list[int] = field(default_factory=list)
    on_tile: int | None = None
    """The tile the player was still on at the end of the events (its time counted up to ``until``)."""

    @property
    def steps(self) -> int:
        return sum(self.visits.values())

    @property
    def total_seconds(self) -> float:
        return sum(self.seconds.values())

    def as_dict(self) -> dict[str, object]:
        return {
            "player": self.player,
            "tiles_visited": self.order,
            "steps": self.steps,
            "visits": {str(tile): n for tile, n in sorted(self.visits.items())},
            "seconds_on_tile": {str(tile): round(s, 3) for tile, s in sorted(self.seconds.items())},
            "total_seconds": round(self.total_seconds, 3),
            "on_tile": self.on_tile,
        }


def tile_visits(events: Iterable[PlayerEntered | PlayerLeft], *, until: float | None = None) -> dict[str, TileVisits]:
    """Fold entered/left events (any order: they are sorted by time, then seq) into visits per player.

    A player still on a tile at the end counts its time up to ``until`` (or the last event's time).
    A ``left`` without its ``entered`` (the range began mid-visit) counts no time.
    """
    ordered = sorted(events, key=lambda e: (e.time, e.seq))
    end = until if until is not None else (ordered[-1].time if ordered else 0.0)
    result: dict[str, TileVisits] = {}
    since: dict[tuple[str, int], float] = {}
    for event in ordered:
        visits = result.setdefault(event.object, TileVisits(event.object))
        key = (event.object, event.tile)
        if isinstance(event, PlayerEntered):
            visits.visits[event.tile] = visits.visits.get(event.tile, 0) + 1
            if event.tile not in visits.order:
                visits.order.append(event.tile)
            since.setdefault(key, event.time)
        else:
            started = since.pop(key, None)
            if started is not None:
                visits.seconds[event.tile] = visits.seconds.get(event.tile, 0.0) + max(0.0, event.time - started)
    for (player, tile), started in since.items():
        visits = result[player]
        visits.seconds[tile] = visits.seconds.get(tile, 0.0) + max(0.0, end - started)
        visits.on_tile = tile
    return result
