"""Reading deployments from disk: rooms and buildings, the room a command means, the object's room."""

from __future__ import annotations

from pathlib import Path

import pytest

from roomsense.agents.runtime.deployment import DeploymentNotFound, load_building, load_deployment
from roomsense.agents.runtime.errors import UsageError

from ...support.rooms import carpet_room, cart, write_deployment

TWO_ROOMS = """
site = "lab"
[zenoh]
router_listen = ["tcp/127.0.0.1:7447"]
[[rooms]]
id = "east"
router_listen = ["tcp/127.0.0.1:7448"]
kqml = { port = 6201 }
[[rooms]]
id = "west"
router_listen = ["tcp/127.0.0.1:7449"]
kqml = { port = 6202 }
""" + cart("stand").replace("[[objects]]", "[[rooms.objects]]")


def test_a_building_gives_the_room_asked_for_or_the_one_its_object_is_in(tmp_path: Path) -> None:
    folder = write_deployment(tmp_path / "building", TWO_ROOMS)
    assert load_deployment(folder, room="east").keys.prefix == "lab/east"
    assert load_deployment(folder, object_id="stand").room == "west"  # listed in the last room
    assert load_deployment(folder, room="building").keys.prefix == "lab/building"
    with pytest.raises(UsageError, match=r"is a building of 2 rooms \(east, west\): say which with --room ROOM"):
        load_deployment(folder)
    assert load_building(folder).room_ids == ("east", "west")


def test_a_single_room_is_itself_and_refuses_another_room_name(tmp_path: Path) -> None:
    folder = write_deployment(tmp_path / "room", carpet_room())
    assert load_deployment(folder).keys.prefix == "lab/test"
    assert load_deployment(folder, room="test").room == "test"
    with pytest.raises(UsageError, match="is the deployment of room 'test', not of 'east'"):
        load_deployment(folder, room="east")
    assert load_building(folder).room_ids == ("test",)


def test_a_folder_without_a_deployment_says_how_to_give_one(tmp_path: Path) -> None:
    with pytest.raises(DeploymentNotFound, match=r"no deployment\.toml there; give one with -d FOLDER"):
        load_deployment(tmp_path)
