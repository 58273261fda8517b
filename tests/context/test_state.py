"""The context state's rules: zone hysteresis, proximity, facing, liveness, floor tiles and k-nearest queries."""

from __future__ import annotations

import math

import pytest

from roomsense.agents.context.errors import QueryError
from roomsense.agents.context.state import ContextState, StateSettings
from roomsense.agents.context.zones import ZoneShape
from roomsense.protocol.messages import (
    FacingBegan,
    FacingEnded,
    ObjectLifted,
    ObjectLost,
    Occupancy,
    PlayerEntered,
    PlayerLeft,
    Pose,
    ProximityBegan,
    ProximityEnded,
    TileOccupancy,
    ZoneEntered,
    ZoneLeft,
)

SQUARE = ZoneShape("square", ((0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0)))


class Poser:
    """Makes successive poses of one object with increasing seq and time."""

    def __init__(self, object_id: str) -> None:
        self.object_id = object_id
        self.seq = 0

    def __call__(self, x: float, y: float, heading: float | None = 0.0, sigma: float = 5.0) -> Pose:
        self.seq += 1
        return Pose(
            object=self.object_id,
            seq=self.seq,
            time=1000.0 + self.seq,
            x=x,
            y=y,
            heading=heading,
            sigma_xy=sigma,
            sigma_heading=None if heading is None else 2.0,
            readers=("R1", "R2", "R3", "R4"),
            estimator="rigid",
        )


def kinds(events: list) -> list[type]:
    return [type(event) for event in events]


def test_zone_entered_only_when_the_uncertainty_circle_is_inside() -> None:
    state = ContextState(StateSettings(zone_sigma_k=2.0), [SQUARE])
    pose = Poser("a")
    # sigma 5 → radius 10: a centre 5 cm from the left edge is inside the polygon but the circle is not
    assert state.update_pose(pose(5.0, 50.0)) == []
    assert state.in_zone("square") == []
    events = state.update_pose(pose(10.5, 50.0))
    assert kinds(events) == [ZoneEntered]
    assert events[0].zone == "square" and events[0].object == "a"
    assert state.in_zone("square") == ["a"]


def test_zone_left_only_when_the_circle_is_fully_outside() -> None:
    state = ContextState(StateSettings(zone_sigma_k=2.0), [SQUARE])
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


def test_a_large_uncertainty_never_enters_a_small_zone() -> None:
    state = ContextState(StateSettings(zone_sigma_k=2.0), [SQUARE])
    pose = Poser("a")
    assert state.update_pose(pose(50.0, 50.0, sigma=30.0)) == []
    assert kinds(state.update_pose(pose(50.0, 50.0, sigma=10.0))) == [ZoneEntered]


def test_concave_zone() -> None:
    ell = ZoneShape("ell", ((0.0, 0.0), (200.0, 0.0), (200.0, 50.0), (50.0, 50.0), (50.0, 200.0), (0.0, 200.0)))
    state = ContextState(StateSettings(zone_sigma_k=1.0), [ell])
    pose = Poser("a")
    assert state.update_pose(pose(150.0, 150.0, sigma=1.0)) == []  # in the notch, outside the polygon
    assert kinds(state.update_pose(pose(25.0, 150.0, sigma=1.0))) == [ZoneEntered]


def test_proximity_begins_and_ends_with_hysteresis() -> None:
    state = ContextState(StateSettings(proximity_cm=100.0, proximity_hysteresis_cm=10.0))
    a, b = Poser("a"), Poser("b")
    state.update_pose(a(0.0, 0.0))
    assert state.update_pose(b(150.0, 0.0)) == []
    events = state.update_pose(b(99.0, 0.0))
    assert kinds(events) == [ProximityBegan]
    assert (events[0].object, events[0].other) == ("b", "a")
    assert events[0].distance == pytest.approx(99.0)
    assert state.view("a")["near"] == ["b"]
    assert state.update_pose(b(109.0, 0.0)) == []  # inside the hysteresis band
    events = state.update_pose(a(-2.0, 0.0))  # the other one moves away
    assert kinds(events) == [ProximityEnded]
    assert events[0].distance == pytest.approx(111.0)
    assert state.near_pairs() == []


def test_proximity_across_grid_cells_and_far_jumps() -> None:
    state = ContextState(StateSettings(proximity_cm=50.0, proximity_hysteresis_cm=5.0))
    a, b = Poser("a"), Poser("b")
    state.update_pose(a(109.0, 109.0))
    assert kinds(state.update_pose(b(111.0, 111.0))) == [ProximityBegan]  # different cells, same pair
    assert kinds(state.update_pose(b(5000.0, -3000.0))) == [ProximityEnded]


def test_proximity_matches_brute_force_on_a_random_walk() -> None:
    import random

    rng = random.Random(7)
    settings = StateSettings(proximity_cm=60.0, proximity_hysteresis_cm=0.0)
    state = ContextState(settings)
    posers = [Poser(f"o{i}") for i in range(30)]
    where: dict[str, tuple[float, float]] = {}
    for _ in range(2000):
        poser = rng.choice(posers)
        x, y = rng.uniform(0, 600), rng.uniform(0, 600)
        where[poser.object_id] = (x, y)
        state.update_pose(poser(x, y))
    expected = sorted((a, b) for a in where for b in where if a < b and math.dist(where[a], where[b]) <= 60.0)
    assert [(a, b) for a, b, _ in state.near_pairs()] == expected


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


def test_lost_token_ends_every_relation() -> None:
    state = ContextState(StateSettings(proximity_cm=100.0, facing_deg=30.0), [SQUARE])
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


def test_events_are_numbered_from_the_base() -> None:
    state = ContextState(StateSettings(), [SQUARE], seq_base=5000)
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


def test_k_nearest_to_a_point_and_to_an_object() -> None:
    state = ContextState()
    for i in range(10):
        state.update_pose(Poser(f"o{i}")(i * 10.0, 0.0))
    assert [o for o, _ in state.nearest(31.0, 0.0, 3)] == ["o3", "o4", "o2"]
    assert [o for o, _ in state.nearest_to("o0", 2)] == ["o1", "o2"]
    assert len(state.nearest(0.0, 0.0, 50)) == 10
    with pytest.raises(QueryError, match="k must be"):
        state.nearest(0.0, 0.0, 0)
    with pytest.raises(QueryError, match="unknown object 'zz'"):
        state.nearest_to("zz", 1)


def test_floor_tiles_from_events_and_snapshots() -> None:
    state = ContextState()
    state.apply_floor_event(PlayerEntered(object="p1", seq=1, time=1.0, floor="f", tile=3, tag="T1"))
    state.apply_floor_event(PlayerEntered(object="p1", seq=2, time=2.0, floor="f", tile=4, tag="T1"))
    assert state.tiles_view() == [{"floor": "f", "tile": 4, "player": "p1", "tag": "T1"}]
    state.apply_floor_event(PlayerLeft(object="p1", seq=3, time=3.0, floor="f", tile=4, tag="T1"))
    assert state.tiles_view() == []
    state.apply_occupancy(Occupancy(floor="f", seq=9, time=4.0, tiles=(TileOccupancy(7, "p2", "T2"),)))
    assert state.players == {"p2": ("f", 7)}


def test_lifted_object_keeps_its_last_pose() -> None:
    state = ContextState()
    pose = Poser("a")
    last = pose(10.0, 20.0)
    state.apply_object_event(ObjectLifted(object="a", seq=2, time=2.0, last=last))
    view = state.view("a")
    assert view["lifted"] is True and view["pose"] == last and view["last_event"] == "object-lifted"


def test_terminals_are_recognised_by_their_estimator() -> None:
    state = ContextState()
    state.update_pose(
        Pose(
            object="t1",
            seq=1,
            time=1.0,
            x=1.0,
            y=2.0,
            heading=None,
            sigma_xy=30.0,
            sigma_heading=None,
            readers=(),
            estimator="wa",
        )
    )
    assert [v["id"] for v in state.views(kind="terminal")] == ["t1"]
    assert "location" in state.changed


def test_facing_matches_brute_force_without_hysteresis() -> None:
    import random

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


def test_bad_settings_name_the_field() -> None:
    from roomsense.agents.context.errors import ContextError

    with pytest.raises(ContextError, match=r"\[context\] proximity_cm must be > 0"):
        StateSettings(proximity_cm=0.0)
    with pytest.raises(ContextError, match="zone_sigma_k must be >= 0"):
        StateSettings(zone_sigma_k=-1.0)
    with pytest.raises(ContextError, match="facing_deg"):
        StateSettings(facing_deg=270.0)
