"""A building: rooms with their routers, room views that work like single-room deployments, whole errors."""

from __future__ import annotations

import msgspec
import pytest

from roomsense.protocol.building import (
    BUILDING_ROOM,
    is_building,
    parse_building,
    single_room_building,
)
from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.errors import ConfigError

from ..support.rooms import CARPET, carpet_room, cart

BUILDING = f"""
site = "lab"
description = "three rooms"
[zenoh]
router_listen = ["tcp/0.0.0.0:7447"]
connect = ["tcp/127.0.0.1:7447"]

[[rooms]]
id = "smart-room"
router_listen = ["tcp/127.0.0.1:7448"]
kqml = {{ port = 6201 }}
{CARPET.replace("[[carpets]]", "[[rooms.carpets]]")}
{cart("stand").replace("[[objects]]", "[[rooms.objects]]")}
[[rooms.zones]]
id = "stage"
polygon = [[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]]

[[rooms]]
id = "hall"
router_listen = ["tcp/127.0.0.1:7449"]
router_links = []
kqml = {{ port = 6202 }}
[[rooms.carpets]]
id = "hall-carpet"
pad_width = 60.0
pad_height = 60.0
tag_width = 8.5
tag_height = 5.5
pads_m = 2
pads_n = 2
columns = 7
rows = 11
"""


def test_a_building_is_told_apart_from_a_room() -> None:
    assert is_building(BUILDING)
    assert not is_building(carpet_room())
    assert not is_building("not = [toml")


def test_a_room_view_is_a_single_room_deployment_under_its_prefix() -> None:
    building = parse_building(BUILDING, source="b.toml", root="deployments/building")
    assert building.room_ids == ("smart-room", "hall")
    room = building.room("smart-room")
    assert room.keys.prefix == "lab/smart-room" and room.root == "deployments/building"
    assert room.zenoh.connect == ("tcp/127.0.0.1:7448",) and room.zenoh.router_listen == ("tcp/127.0.0.1:7448",)
    assert room.zenoh.router_connect == ("tcp/127.0.0.1:7447",)  # the building router, 0.0.0.0 read as loopback
    assert room.kqml.port == 6201 and [z.id for z in room.zones] == ["stage"]
    assert [(c.id, c.room) for c in room.carpets] == [("main", "smart-room"), ("hall-carpet", "hall")]
    assert [o.id for o in room.objects] == ["stand"]
    hall = building.room("hall")
    assert hall.zenoh.router_connect == () and hall.objects == ()  # router_links = [] links it to nothing
    assert building.room_of_object("stand") == "smart-room"
    site = building.site_view()
    assert site.keys.prefix == f"lab/{BUILDING_ROOM}" and site.zenoh.connect == ("tcp/127.0.0.1:7447",)
    assert [o.id for o in site.objects] == ["stand"]


def test_a_single_room_is_a_building_of_one_room_whose_view_is_itself() -> None:
    room = parse_deployment(carpet_room() + cart("stand"))
    building = single_room_building(room)
    view = building.room(room.room)
    marked = tuple(msgspec.structs.replace(c, room=room.room) for c in room.carpets)
    assert view == msgspec.structs.replace(room, carpets=marked)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (('id = "hall"', 'id = "building"'), "$.rooms[1].id: 'building' is the building's own key chunk"),
        (('id = "hall"', 'id = "smart-room"'), "$.rooms[1].id: duplicate room id 'smart-room'"),
        (("port = 6202", "port = 6201"), "$.rooms[1].kqml.port: 127.0.0.1:6201 is room 'smart-room'"),
        (('id = "hall-carpet"', 'id = "main"'), "$.rooms[1].carpets: carpet 'main' lies in room 'smart-room'"),
        (("[[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]]", "[[0.0, 0.0]]"), "$.rooms[0].zones[0].polygon"),
        (('router_listen = ["tcp/127.0.0.1:7449"]', "router_listne = []"), "$.rooms[1]: Object contains unknown"),
    ],
)
def test_errors_name_the_room_and_the_field(change: tuple[str, str], message: str) -> None:
    text = BUILDING.replace(*change)
    with pytest.raises(ConfigError) as caught:
        parse_building(text, source="b.toml")
    assert f"b.toml: {message}" in str(caught.value), str(caught.value)


def test_an_unknown_key_in_a_room_names_the_known_ones() -> None:
    with pytest.raises(ConfigError, match=r"did you mean `router_links`\?$"):
        parse_building(BUILDING.replace("router_links = []", "router_link = []"), source="b.toml")
