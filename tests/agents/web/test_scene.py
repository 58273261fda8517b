"""The scene: each room of a deployment drawn to scale, before any sample arrives."""

from __future__ import annotations

from pathlib import Path

import pytest

from roomsense.agents.floor.registry import StudentRegistry
from roomsense.agents.runtime import load_deployment
from roomsense.agents.runtime.deployment import load_building
from roomsense.agents.web.app import tiles_at
from roomsense.agents.web.names import students
from roomsense.agents.web.scene import scene
from roomsense.protocol.building import single_room_building
from roomsense.protocol.deployment import parse_deployment

ROOT = Path(__file__).resolve().parents[3]


def test_the_smart_room_to_scale() -> None:
    deployment = load_deployment(ROOT / "deployments" / "smart-room")
    found = scene(single_room_building(deployment), single=True)
    assert found["site"] == "lab" and found["building"] is False
    [room] = found["rooms"]
    assert room["id"] == "smart-room" and room["prefix"] == "lab/smart-room"
    [carpet] = room["carpets"]
    assert (carpet["width"], carpet["height"], carpet["rotation"]) == (300.0, 180.0, 0.0)
    assert len(carpet["pads"]) == 15 and len(carpet["tags"]) == 15 * 39
    assert carpet["tag_size"] == [8.5, 5.5]
    # tag centres by eq. (1)-(2): cell (1,1,1,1) at (4.25, 2.75); the checkerboard leaves (1,1,2,1) bare
    assert [4.25, 2.75] in carpet["tags"] and [12.75, 2.75] not in carpet["tags"]
    assert {z["id"] for z in room["zones"]} == {"sunlit", "audience", "stage"}
    assert {o["id"]: (o["a"], o["b"]) for o in room["objects"]}["board-1"] == (40.0, 90.0)
    assert room["bounds"] == [0.0, 0.0, 300.0, 320.0]


def test_a_rotated_carpet_keeps_its_frame() -> None:
    text = """
site = "lab"
room = "r"
[[carpets]]
id = "c"
pad_width = 60.0
pad_height = 60.0
tag_width = 8.5
tag_height = 5.5
pads_m = 2
pads_n = 1
columns = 7
rows = 11
origin = [100.0, 50.0]
axis = [0.0, 1.0]
"""
    [room] = scene(single_room_building(parse_deployment(text)), single=True)["rooms"]
    [carpet] = room["carpets"]
    assert carpet["rotation"] == pytest.approx(90.0)
    assert carpet["corners"][1] == pytest.approx([100.0, 170.0])  # 120 cm along the carpet's x, which is the room's y
    assert room["bounds"] == pytest.approx([40.0, 50.0, 100.0, 170.0])


def test_a_building_has_every_room_and_its_floors_and_grids() -> None:
    building = load_building(ROOT / "deployments" / "building")
    found = scene(building, single=False)
    rooms = {room["id"]: room for room in found["rooms"]}
    assert found["building"] is True and set(rooms) == {"smart-room", "playground", "tag-grid"}
    [floor] = rooms["playground"]["floors"]
    assert len(floor["tiles"]) == 12 and floor["tiles"][4] == {"tile": 5, "x": 0.0, "y": 50.0}
    [grid] = rooms["tag-grid"]["grids"]
    assert (grid["length"], grid["width"], grid["spacing"]) == (1200.0, 800.0, 100.0)
    assert {t["id"] for t in rooms["tag-grid"]["terminals"]} == {"phone-1", "phone-2", "tablet"}


def test_students_come_from_the_deployment_and_the_registry(tmp_path: Path) -> None:
    text = f"""
site = "school"
room = "p"
[[floors]]
id = "f"
tiles = 4
columns = 2
students_db = "sqlite:///{tmp_path}/students.sqlite3"
[[floors.students]]
id = "amira"
name = "Amira"
class = "3A"
tags = ["0A00B1C2D3"]
"""
    deployment = parse_deployment(text)
    floor = deployment.floors[0]
    assert students(deployment, floor) == {"amira": {"name": "Amira", "class": "3A", "tags": ["0A00B1C2D3"]}}
    assert not (tmp_path / "students.sqlite3").exists()  # reading never creates the registry
    with StudentRegistry(tmp_path / "students.sqlite3") as registry:
        registry.add("nour", "Nour <b>", ["0A00B1C2D9"], class_name="3C")
    found = students(deployment, floor)
    assert found["nour"] == {"name": "Nour <b>", "class": "3C", "tags": ["0A00B1C2D9"]}
    assert found["amira"]["name"] == "Amira"


def test_who_stood_where_follows_the_floor_events() -> None:
    events = [
        {"type": "player-entered", "floor": "f", "object": "amira", "tile": 3, "time": 1.0},
        {"type": "player-entered", "floor": "f", "object": "omar", "tile": 5, "time": 2.0},
        {"type": "player-left", "floor": "f", "object": "amira", "tile": 3, "time": 3.0},
        {"type": "player-entered", "floor": "f", "object": "amira", "tile": 4, "time": 3.1},
        {"type": "player-left", "floor": "f", "object": "omar", "tile": 5, "time": 4.0},
    ]
    assert tiles_at(events) == {"f": [{"tile": 4, "player": "amira"}]}
    assert tiles_at(events[:2]) == {"f": [{"tile": 3, "player": "amira"}, {"tile": 5, "player": "omar"}]}
