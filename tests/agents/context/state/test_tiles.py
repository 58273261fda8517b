"""Floor tiles: players on tiles from floor events, and a floor's occupancy snapshot replacing what was known."""

from __future__ import annotations

from roomsense.agents.context.state import ContextState
from roomsense.protocol.messages import Occupancy, PlayerEntered, PlayerLeft, TileOccupancy

from .conftest import Poser


def test_floor_tiles_from_events_and_snapshots() -> None:
    state = ContextState()
    state.apply_floor_event(PlayerEntered(object="p1", seq=1, time=1.0, floor="f", tile=3, tag="T1"))
    state.apply_floor_event(PlayerEntered(object="p1", seq=2, time=2.0, floor="f", tile=4, tag="T1"))
    assert state.tiles_view() == [{"floor": "f", "tile": 4, "player": "p1", "tag": "T1"}]
    assert "on-tile" in state.changed
    state.apply_floor_event(PlayerLeft(object="p1", seq=3, time=3.0, floor="f", tile=4, tag="T1"))
    assert state.tiles_view() == []
    state.apply_occupancy(Occupancy(floor="f", seq=9, time=4.0, tiles=(TileOccupancy(7, "p2", "T2"),)))
    assert state.players == {"p2": ("f", 7)}


def test_a_snapshot_replaces_one_floor_only() -> None:
    state = ContextState()
    state.apply_floor_event(PlayerEntered(object="p1", seq=1, time=1.0, floor="f", tile=3, tag="T1"))
    state.apply_floor_event(PlayerEntered(object="p9", seq=1, time=1.0, floor="g", tile=1, tag="T9"))
    state.apply_occupancy(Occupancy(floor="f", seq=2, time=2.0, tiles=(TileOccupancy(5, "p2", "T2"),)))
    assert state.tiles == {("f", 5): ("p2", "T2"), ("g", 1): ("p9", "T9")}
    assert state.players == {"p2": ("f", 5), "p9": ("g", 1)}


def test_an_object_view_names_its_tile() -> None:
    state = ContextState()
    state.update_pose(Poser("p1")(10.0, 10.0))
    state.apply_floor_event(PlayerEntered(object="p1", seq=1, time=1.0, floor="f", tile=3, tag="T1"))
    assert state.view("p1")["tile"] == {"floor": "f", "tile": 3}
