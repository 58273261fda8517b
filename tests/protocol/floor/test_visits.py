"""Tiles visited and time on tiles, folded from floor events."""

from __future__ import annotations

import pytest

from roomsense.protocol.floor.visits import tile_visits
from roomsense.protocol.messages import PlayerEntered, PlayerLeft

TAG = "0A00B1C2D3"


def entered(seq: int, t: float, tile: int, who: str = "amira") -> PlayerEntered:
    return PlayerEntered(object=who, seq=seq, time=t, floor="f", tile=tile, tag=TAG)


def left(seq: int, t: float, tile: int, who: str = "amira") -> PlayerLeft:
    return PlayerLeft(object=who, seq=seq, time=t, floor="f", tile=tile, tag=TAG)


def test_visits_and_seconds_per_tile() -> None:
    events = [
        entered(1, 10.0, 1),
        left(2, 12.0, 1),
        entered(3, 12.0, 2),
        left(4, 15.0, 2),
        entered(5, 15.0, 1),
        left(6, 16.5, 1),
        entered(7, 16.5, 5),
    ]
    visits = tile_visits(reversed(events), until=20.0)["amira"]
    assert visits.order == [1, 2, 5]
    assert visits.visits == {1: 2, 2: 1, 5: 1}
    assert visits.seconds == pytest.approx({1: 3.5, 2: 3.0, 5: 3.5})
    assert visits.on_tile == 5
    assert visits.steps == 4
    assert visits.as_dict()["total_seconds"] == pytest.approx(10.0)


def test_a_range_starting_mid_visit_counts_no_time_for_it() -> None:
    visits = tile_visits([left(9, 5.0, 3), entered(10, 5.0, 4), left(11, 6.0, 4)])["amira"]
    assert visits.visits == {4: 1}
    assert visits.seconds == {4: 1.0}
    assert visits.on_tile is None
