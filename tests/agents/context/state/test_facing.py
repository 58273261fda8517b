"""Facing: objects and zone centroids within the heading's angle and range, with hysteresis, evaluated in batches."""

from __future__ import annotations

import math
import random

from roomsense.agents.context.state import ContextState, StateSettings, ZoneShape
from roomsense.protocol.messages import FacingBegan, FacingEnded

from .conftest import Poser, kinds


def test_facing_an_object_begins_and_ends() -> None:
    state = ContextState(StateSettings(facing_deg=30.0, facing_hysteresis_deg=5.0, facing_range_cm=500.0))
    viewer, target = Poser("viewer"), Poser("target")
    state.update_pose(target(300.0, 0.0, heading=None))
    state.update_pose(viewer(0.0, 0.0, heading=90.0))
    assert state.evaluate_facing() == []
    state.update_pose(viewer(0.0, 0.0, heading=25.0))
    events = state.evaluate_facing()
    assert kinds(events) == [FacingBegan]
    assert (events[0].object, events[0].target, events[0].target_kind) == ("viewer", "target", "object")
    state.update_pose(viewer(0.0, 0.0, heading=33.0))  # within the hysteresis
    assert state.evaluate_facing() == []
    state.update_pose(target(600.0, 0.0, heading=None))  # the target walks out of range
    events = state.evaluate_facing()
    assert kinds(events) == [FacingEnded]
    assert state.facing_pairs() == []


def test_facing_is_evaluated_only_for_what_moved() -> None:
    state = ContextState(StateSettings(facing_deg=30.0, facing_range_cm=500.0))
    viewer, target = Poser("viewer"), Poser("target")
    state.update_pose(target(300.0, 0.0, heading=None))
    state.update_pose(viewer(0.0, 0.0, heading=0.0))
    assert kinds(state.evaluate_facing()) == [FacingBegan]
    assert state.evaluate_facing() == []  # nothing moved since
    assert state.facing_pairs() == [("viewer", "target", "object")]


def test_facing_a_zone_and_the_reverse_direction() -> None:
    zone = ZoneShape("screen", ((400.0, -50.0), (500.0, -50.0), (500.0, 50.0), (400.0, 50.0)))
    state = ContextState(StateSettings(facing_deg=20.0, facing_range_cm=800.0), [zone])
    a, b = Poser("a"), Poser("b")
    state.update_pose(a(0.0, 0.0, heading=0.0))
    events = state.evaluate_facing()
    assert [(e.target, e.target_kind) for e in events] == [("screen", "zone")]
    state.update_pose(b(-200.0, 0.0, heading=0.0))  # b looks at a's back: b faces a, a does not face b
    events = state.evaluate_facing()
    assert [(e.object, e.target, e.target_kind) for e in events] == [("b", "a", "object"), ("b", "screen", "zone")]
    assert ("a", "b", "object") not in state.facing_pairs()


def test_facing_matches_brute_force_without_hysteresis() -> None:
    rng = random.Random(11)
    settings = StateSettings(
        facing_deg=25.0, facing_hysteresis_deg=0.0, facing_range_cm=300.0, proximity_hysteresis_cm=0.0
    )
    state = ContextState(settings)
    posers = {f"o{i}": Poser(f"o{i}") for i in range(40)}
    where: dict[str, tuple[float, float, float | None]] = {}
    for step in range(600):
        object_id = rng.choice(sorted(posers))
        heading = None if rng.random() < 0.1 else rng.uniform(0, 360)
        x, y = rng.uniform(0, 1500), rng.uniform(0, 1500)
        where[object_id] = (x, y, heading)
        state.update_pose(posers[object_id](x, y, heading=heading))
        if step % 7 == 0:
            state.evaluate_facing()
    state.evaluate_facing()

    def faces(a: str, b: str) -> bool:
        ax, ay, heading = where[a]
        bx, by, _ = where[b]
        if heading is None or a == b:
            return False
        distance = math.hypot(bx - ax, by - ay)
        bearing = math.degrees(math.atan2(by - ay, bx - ax))
        off = abs((bearing - heading + 180.0) % 360.0 - 180.0)
        return distance <= 300.0 and off <= 25.0

    expected = sorted((a, b, "object") for a in where for b in where if faces(a, b))
    assert expected, "the random room should hold some facing pairs"
    assert state.facing_pairs() == expected


def test_a_lost_viewer_ends_its_facing_once() -> None:
    """When a viewer is lost its facing ends with it; its target moving later ends nothing a second time."""
    state = ContextState(StateSettings(facing_deg=30.0, facing_range_cm=500.0))
    viewer, target = Poser("viewer"), Poser("target")
    state.update_pose(target(300.0, 0.0, heading=None))
    state.update_pose(viewer(0.0, 0.0, heading=0.0))
    assert kinds(state.evaluate_facing()) == [FacingBegan]
    state.set_token("viewer", True)
    lost = state.set_token("viewer", False)
    assert [(type(e).__name__, e.object, getattr(e, "target", None)) for e in lost] == [
        ("ObjectLost", "viewer", None),
        ("FacingEnded", "viewer", "target"),
    ]
    state.update_pose(target(310.0, 0.0, heading=None))
    assert state.evaluate_facing() == []
    assert state.tracked("target").faced_by == set()
