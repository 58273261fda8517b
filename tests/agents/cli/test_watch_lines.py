"""What ``roomsense watch`` prints in its detail column for the events of objects moving between rooms."""

from __future__ import annotations

from roomsense.agents.cli.watch import details
from roomsense.protocol import messages as m


def test_handover_events_name_the_other_room() -> None:
    common = {"object": "cart", "seq": 7, "time": 1.0}
    assert details(m.ObjectLeaving(**common, to_room="hall")) == "to hall"
    assert details(m.ObjectLeftRoom(**common, to_room="hall")) == "to hall"
    assert details(m.ObjectEntering(**common, from_room="smart-room")) == "from smart-room"
    assert details(m.ObjectEnteredRoom(**common, from_room="smart-room")) == "from smart-room"
    assert details(m.ObjectChangedRoom(**common, from_room="smart-room", room="hall")) == "smart-room -> hall"


def test_an_entered_room_event_shows_its_first_pose() -> None:
    pose = m.Pose(
        object="cart",
        seq=7,
        time=1.0,
        x=310.0,
        y=80.0,
        heading=0.0,
        sigma_xy=1.0,
        sigma_heading=1.0,
        readers=("R1",),
        estimator="rigid",
    )
    line = details(m.ObjectEnteredRoom(object="cart", seq=8, time=1.0, from_room="smart-room", pose=pose))
    assert line.startswith("from smart-room x=310.0")
