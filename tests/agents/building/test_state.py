"""The containment rule on its own: rooms change on a handover only, never back on a late pose."""

from __future__ import annotations

import pytest

from roomsense.agents.building.errors import QueryError
from roomsense.agents.building.events import ObjectChangedRoom
from roomsense.agents.building.state import BuildingState
from roomsense.protocol.messages import Pose


def state() -> BuildingState:
    return BuildingState(
        ("east", "west", "attic"), terminals=("t1",), clock=lambda: (1000.0, "1/abc"), seq_base=500, lost_after_s=2.0
    )


def pose(object_id: str, seq: int, x: float = 10.0, estimator: str = "rigid") -> Pose:
    return Pose(object_id, seq, 1000.0, x, 20.0, 0.0, 1.0, 1.0, ("R1",), estimator)


def test_the_first_room_is_silent_and_a_handover_is_one_event() -> None:
    s = state()
    assert s.token("east", "cart", True, 0.0) == []
    assert s.update_pose("east", pose("cart", 1)) == []
    assert s.objects["cart"].room == "east" and s.changed == {"alive", "room", "pose"}
    assert s.token("west", "cart", True, 1.0) == []  # a token in west before any pose there: still east
    assert s.objects["cart"].room == "east"
    events = s.update_pose("west", pose("cart", 2, 500.0))
    assert events == [
        ObjectChangedRoom(object="cart", seq=501, time=1000.0, from_room="east", room="west", hlc="1/abc")
    ]
    assert s.token("east", "cart", False, 2.0) == []
    assert s.update_pose("east", pose("cart", 1)) == [] and s.late_poses == 1  # late: never back
    assert s.update_pose("east", pose("cart", 3)) == [] and s.strays == 1  # no token in east: a stray
    assert s.objects["cart"].room == "west"
    assert s.by_room() == {"east": [], "west": ["cart"], "attic": []}


def test_a_pose_before_its_token_waits_for_the_token() -> None:
    s = state()
    s.token("east", "cart", True, 0.0)
    s.update_pose("east", pose("cart", 1))
    s.token("east", "cart", False, 1.0)  # the agent drops east's token first …
    assert s.update_pose("west", pose("cart", 2)) == []  # … its first west pose overtakes its west token
    assert s.objects["cart"].room == "east" and s.objects["cart"].alive is True  # within the exit delay
    [event] = s.token("west", "cart", True, 1.5)
    assert (event.from_room, event.room) == ("east", "west")
    s.expire(10.0)
    assert s.objects["cart"].alive is True  # its token came back in time: never lost


def test_lost_after_the_exit_delay_and_back_with_a_token_and_a_pose() -> None:
    s = state()
    s.token("east", "stand", True, 0.0)
    s.update_pose("east", pose("stand", 1))
    s.token("east", "stand", False, 1.0)
    s.expire(2.5)
    assert s.objects["stand"].alive is True
    s.expire(3.0)
    assert s.objects["stand"].alive is False and s.objects["stand"].room == "east"
    assert s.by_room()["east"] == []
    s.token("west", "stand", True, 4.0)  # a restarted agent, in west
    assert s.objects["stand"].alive is True and s.objects["stand"].room == "east"
    [event] = s.update_pose("west", pose("stand", 10))
    assert (event.from_room, event.room) == ("east", "west")


def test_terminals_views_and_errors() -> None:
    s = state()
    s.token("east", "t1", True, 0.0, kind="terminal")
    s.token("west", "probe", True, 0.0)
    s.update_pose("west", pose("probe", 1, estimator="wa"))
    assert s.objects["t1"].kind == "terminal" and s.objects["probe"].kind == "terminal"
    assert s.objects["t1"].room == "east" and s.objects["t1"].pose is None  # a token only: its room
    assert s.where("probe")["room"] == "west"
    with pytest.raises(QueryError, match=r"unknown object 'lamp': .* \(known: probe, t1\)"):
        s.where("lamp")
    with pytest.raises(QueryError, match="unknown room 'cellar': the building's rooms are east, west, attic"):
        s.in_room("cellar")
    assert [v["id"] for v in s.views(room="west")] == ["probe"]
