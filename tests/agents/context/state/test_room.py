"""The context state's public face: every rule together, in the order and numbering of the derived events,
liveness, stale poses and object events."""

from __future__ import annotations

import itertools
import math

import msgspec
import pytest

from roomsense.agents.context.state import ContextState, StateSettings, ZoneShape
from roomsense.protocol.messages import (
    FacingEnded,
    ObjectLifted,
    ObjectLost,
    ObjectPlaced,
    Pose,
    ProximityEnded,
    ZoneLeft,
)

from .conftest import Poser, kinds

SCRIPTED_EVENTS = [
    (7001, "zone-entered", "a", "square", 1.0),
    (7002, "proximity-began", "b", "a", 2.0),
    (7003, "proximity-began", "c", "b", 3.0),
    (7004, "facing-began", "a", "b", 4.0),
    (7005, "facing-began", "a", "c", 5.0),
    (7006, "facing-began", "b", "a", 6.0),
    (7007, "facing-began", "a", "screen", 7.0),
    (7008, "facing-began", "b", "square", 8.0),
    (7009, "facing-ended", "a", "b", 9.0),
    (7010, "facing-ended", "a", "c", 10.0),
    (7011, "facing-ended", "a", "screen", 11.0),
    (7012, "zone-left", "a", "square", 12.0),
    (7013, "proximity-ended", "a", "b", 13.0),
    (7014, "facing-began", "a", "b", 14.0),
    (7015, "facing-began", "a", "c", 15.0),
    (7016, "facing-began", "a", "square", 16.0),
    (7017, "facing-began", "a", "screen", 17.0),
    (7018, "object-lost", "b", None, 18.0),
    (7019, "proximity-ended", "b", "c", 19.0),
    (7020, "facing-ended", "b", "a", 20.0),
    (7021, "facing-ended", "b", "square", 21.0),
    (7022, "facing-ended", "a", "b", 22.0),
    (7023, "facing-began", "c", "screen", 23.0),
]
"""(seq, type, object, zone/other/target, time) of the scripted room below, in the order they are made."""


def test_every_rule_numbers_its_events_in_one_sequence(square: ZoneShape) -> None:
    screen = ZoneShape("screen", ((400.0, -50.0), (500.0, -50.0), (500.0, 50.0), (400.0, 50.0)))
    ticks = itertools.count(1)
    settings = StateSettings(proximity_cm=100.0, facing_deg=30.0, facing_range_cm=500.0)
    state = ContextState(settings, [square, screen], clock=lambda: (float(next(ticks)), ""), seq_base=7000)
    a, b, c = Poser("a"), Poser("b"), Poser("c")
    events = []
    for name in "abc":
        events += state.set_token(name, True)
    events += state.update_pose(a(50.0, 50.0, heading=0.0))
    events += state.update_pose(b(120.0, 50.0, heading=180.0))
    events += state.update_pose(c(200.0, 60.0, heading=None))
    events += state.evaluate_facing()
    events += state.update_pose(a(50.0, 50.0, heading=90.0))
    events += state.evaluate_facing()
    events += state.update_pose(a(-20.0, 50.0, heading=0.0))
    events += state.evaluate_facing()
    events += state.set_token("b", False)
    events += state.update_pose(c(300.0, 60.0, heading=0.0))
    events += state.evaluate_facing()

    def described(event: object) -> tuple[object, ...]:
        related = getattr(event, "zone", None) or getattr(event, "other", None) or getattr(event, "target", None)
        return (event.seq, event.__struct_config__.tag, event.object, related, event.time)  # type: ignore[attr-defined]

    assert [described(event) for event in events] == SCRIPTED_EVENTS
    assert state.seq == 7023


def test_lost_token_ends_every_relation(square: ZoneShape) -> None:
    state = ContextState(StateSettings(proximity_cm=100.0, facing_deg=30.0), [square])
    a, b = Poser("a"), Poser("b")
    state.set_token("a", True)
    state.set_token("b", True)
    state.update_pose(a(50.0, 50.0, heading=0.0))
    state.update_pose(b(80.0, 50.0, heading=180.0))
    state.evaluate_facing()
    events = state.set_token("a", False)
    assert kinds(events)[0] is ObjectLost
    assert set(kinds(events)) == {ObjectLost, ZoneLeft, ProximityEnded, FacingEnded}
    assert state.view("a")["alive"] is False
    assert state.near_pairs() == [] and state.facing_pairs() == []
    assert state.nearest(0.0, 0.0, 5) == [("b", pytest.approx(math.hypot(80, 50)))]
    assert state.set_token("a", False) == []  # once only


def test_events_are_numbered_from_the_base(square: ZoneShape) -> None:
    state = ContextState(StateSettings(), [square], seq_base=5000)
    pose = Poser("a")
    state.update_pose(pose(50.0, 50.0))
    state.update_pose(pose(500.0, 50.0))
    assert state.seq == 5002


def test_stale_and_duplicate_poses_are_ignored() -> None:
    state = ContextState()
    pose = Poser("a")
    newer = pose(10.0, 10.0)
    older = Pose(**{**{f: getattr(newer, f) for f in newer.__struct_fields__}, "seq": 0, "time": 10.0, "x": 99.0})
    state.update_pose(newer)
    state.update_pose(newer)
    state.update_pose(older)
    assert state.view("a")["pose"].x == 10.0
    assert state.stale_poses == 2


def test_lifted_object_keeps_its_last_pose() -> None:
    state = ContextState()
    pose = Poser("a")
    last = pose(10.0, 20.0)
    state.apply_object_event(ObjectLifted(object="a", seq=2, time=2.0, last=last))
    view = state.view("a")
    assert view["lifted"] is True and view["pose"] == last and view["last_event"] == "object-lifted"


def test_a_pose_riding_on_an_event_is_as_new_as_the_event() -> None:
    state = ContextState()
    pose = Poser("a")
    first = pose(10.0, 20.0)
    state.update_pose(first)
    moved = msgspec.structs.replace(first, x=30.0)  # same seq and time: alone it would be stale
    state.apply_object_event(ObjectPlaced(object="a", seq=9, time=first.time, pose=moved))
    tracked = state.tracked("a")
    assert tracked.pose is not None and (tracked.pose.x, tracked.pose.seq) == (30.0, 9)
    assert state.stale_poses == 0
    assert tracked.last_event == "object-placed"
