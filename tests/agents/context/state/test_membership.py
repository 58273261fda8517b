"""Zone membership: entering and leaving with the uncertainty circle, so a pose on an edge never flaps."""

from __future__ import annotations

import pytest

from roomsense.agents.context.errors import QueryError
from roomsense.agents.context.state import ContextState, StateSettings, ZoneShape
from roomsense.protocol.messages import ZoneEntered, ZoneLeft

from .conftest import Poser, kinds


def test_zone_entered_only_when_the_uncertainty_circle_is_inside(square: ZoneShape) -> None:
    state = ContextState(StateSettings(zone_sigma_k=2.0), [square])
    pose = Poser("a")
    # sigma 5 → radius 10: a centre 5 cm from the left edge is inside the polygon but the circle is not
    assert state.update_pose(pose(5.0, 50.0)) == []
    assert state.in_zone("square") == []
    events = state.update_pose(pose(10.5, 50.0))
    assert kinds(events) == [ZoneEntered]
    assert events[0].zone == "square" and events[0].object == "a"
    assert state.in_zone("square") == ["a"]
    assert "in-zone" in state.changed


def test_zone_left_only_when_the_circle_is_fully_outside(square: ZoneShape) -> None:
    state = ContextState(StateSettings(zone_sigma_k=2.0), [square])
    pose = Poser("a")
    state.update_pose(pose(50.0, 50.0))
    # straddling the edge both ways keeps the membership (no flapping)
    for x in (-5.0, 5.0, -9.0, 3.0, -9.9):
        assert state.update_pose(pose(x, 50.0)) == [], x
        assert state.in_zone("square") == ["a"]
    events = state.update_pose(pose(-10.5, 50.0))
    assert kinds(events) == [ZoneLeft]
    assert state.in_zone("square") == []
    # and straddling from outside does not enter again
    assert state.update_pose(pose(5.0, 50.0)) == []


def test_a_large_uncertainty_never_enters_a_small_zone(square: ZoneShape) -> None:
    state = ContextState(StateSettings(zone_sigma_k=2.0), [square])
    pose = Poser("a")
    assert state.update_pose(pose(50.0, 50.0, sigma=30.0)) == []
    assert kinds(state.update_pose(pose(50.0, 50.0, sigma=10.0))) == [ZoneEntered]


def test_concave_zone() -> None:
    ell = ZoneShape("ell", ((0.0, 0.0), (200.0, 0.0), (200.0, 50.0), (50.0, 50.0), (50.0, 200.0), (0.0, 200.0)))
    state = ContextState(StateSettings(zone_sigma_k=1.0), [ell])
    pose = Poser("a")
    assert state.update_pose(pose(150.0, 150.0, sigma=1.0)) == []  # in the notch, outside the polygon
    assert kinds(state.update_pose(pose(25.0, 150.0, sigma=1.0))) == [ZoneEntered]


def test_zones_of_lists_every_zone_and_an_unknown_zone_is_refused(square: ZoneShape) -> None:
    far = ZoneShape("far", ((500.0, 500.0), (600.0, 500.0), (600.0, 600.0), (500.0, 600.0)))
    state = ContextState(StateSettings(zone_sigma_k=1.0), [far, square])
    state.update_pose(Poser("b")(50.0, 50.0))
    state.update_pose(Poser("a")(40.0, 60.0))
    assert state.zones_of() == {"far": [], "square": ["a", "b"]}
    with pytest.raises(QueryError, match=r"unknown zone 'stage' \(known: far, square\)"):
        state.in_zone("stage")
