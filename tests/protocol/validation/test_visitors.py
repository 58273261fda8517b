"""In a building an object listed in one room is taken in every room: it may walk in; an unlisted id still is not."""

from __future__ import annotations

import pytest

from roomsense.protocol.building import parse_building
from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.validation import SampleValidator, reasons
from roomsense.protocol.validation.reasons import SampleRefused

from ...support.rooms import CARPET, carpet_room, cart

BUILDING = f"""
site = "lab"
[zenoh]
router_listen = ["tcp/127.0.3.1:7447"]
[[rooms]]
id = "smart-room"
router_listen = ["tcp/127.0.1.1:7447"]
kqml = {{ enabled = false }}
{CARPET.replace("[[carpets]]", "[[rooms.carpets]]")}
{cart("walker").replace("[[objects]]", "[[rooms.objects]]")}
[[rooms]]
id = "hall"
router_listen = ["tcp/127.0.2.1:7447"]
kqml = {{ enabled = false }}
"""


def test_a_rooms_view_names_the_other_rooms_objects_as_visitors() -> None:
    building = parse_building(BUILDING)
    hall = building.room("hall")
    assert hall.objects == () and hall.visitors == ("walker",)
    assert building.room("smart-room").visitors == ()
    assert parse_deployment(carpet_room() + cart("cart")).visitors == ()  # a single room has none


def test_a_visitor_is_taken_and_a_stranger_refused() -> None:
    validator = SampleValidator(parse_building(BUILDING).room("hall"))
    validator.check_object("walker")
    with pytest.raises(SampleRefused) as refused:
        validator.check_object("stranger")
    assert refused.value.reason == reasons.UNKNOWN_OBJECT
