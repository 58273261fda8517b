"""Objects that walk between rooms: the room they leave lets them go, the room they enter announces them."""

from __future__ import annotations

import math

import pytest

from roomsense.agents.context.errors import QueryError
from roomsense.agents.context.state import ContextState, StateSettings, ZoneShape
from roomsense.protocol.messages import (
    FacingEnded,
    ObjectEnteredRoom,
    ObjectEntering,
    ObjectLeaving,
    ObjectLeftRoom,
    ProximityEnded,
    ZoneLeft,
)

from .conftest import Poser, kinds


def test_an_object_that_leaves_ends_its_relations_and_is_forgotten_without_a_loss(square: ZoneShape) -> None:
    state = ContextState(StateSettings(proximity_cm=100.0, facing_deg=30.0), [square])
    a, b = Poser("a"), Poser("b")
    state.set_token("a", True)
    state.set_token("b", True)
    state.update_pose(a(50.0, 50.0, heading=0.0))
    state.update_pose(b(80.0, 50.0, heading=180.0))
    state.evaluate_facing()
    events = state.apply_object_event(ObjectLeaving(object="a", seq=a.seq + 1, time=2000.0, to_room="hall"))
    assert kinds(events)[0] is ObjectLeftRoom and events[0].to_room == "hall" and events[0].object == "a"
    assert set(kinds(events)) == {ObjectLeftRoom, ZoneLeft, ProximityEnded, FacingEnded}
    assert "a" not in state and state.object_ids() == ["b"]
    assert state.near_pairs() == [] and state.facing_pairs() == [] and state.in_zone("square") == ["b"]
    assert state.nearest(0.0, 0.0, 5) == [("b", pytest.approx(math.hypot(80, 50)))]
    with pytest.raises(QueryError, match="unknown object 'a'"):
        state.view("a")
    assert state.set_token("a", False) == []  # its token goes with the handover: no object-lost
    assert (state.left, state.entered) == (1, 0)


def test_an_object_that_enters_is_announced_with_its_first_pose() -> None:
    state = ContextState(StateSettings())
    a = Poser("a")
    a.seq = 500  # its numbers run on from the room it came from
    state.set_token("a", True)
    assert state.apply_object_event(ObjectEntering(object="a", seq=501, time=2000.0, from_room="smart-room")) == []
    a.seq = 501
    first = a(10.0, 20.0)
    events = state.update_pose(first)
    assert kinds(events) == [ObjectEnteredRoom]
    assert (events[0].object, events[0].from_room, events[0].pose) == ("a", "smart-room", first)
    assert state.update_pose(a(11.0, 20.0)) == []  # once
    assert state.object_ids() == ["a"] and (state.left, state.entered) == (0, 1)


def test_a_first_pose_that_overtook_the_entering_event_is_announced_by_the_event() -> None:
    state = ContextState(StateSettings())
    a = Poser("a")
    a.seq = 501
    first = a(10.0, 20.0)
    assert state.update_pose(first) == []
    events = state.apply_object_event(ObjectEntering(object="a", seq=501, time=2000.0, from_room="smart-room"))
    assert kinds(events) == [ObjectEnteredRoom] and events[0].pose == first


def test_an_object_that_comes_back_is_tracked_anew(square: ZoneShape) -> None:
    state = ContextState(StateSettings(), [square])
    a = Poser("a")
    state.update_pose(a(50.0, 50.0))
    state.apply_object_event(ObjectLeaving(object="a", seq=a.seq + 1, time=2000.0, to_room="hall"))
    a.seq += 5
    state.apply_object_event(ObjectEntering(object="a", seq=a.seq, time=2005.0, from_room="hall"))
    events = state.update_pose(a(60.0, 50.0))
    assert kinds(events)[0] is ObjectEnteredRoom and events[0].from_room == "hall"
    assert state.in_zone("square") == ["a"] and state.view("a")["pose"].x == 60.0
