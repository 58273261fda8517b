"""``roomsense agent history`` in a building: ``--room building`` for the one store, a room's own, the refusals."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from ...support.processes import roomsense_command, terminate_all
from ...support.waiting import wait_for
from .building import House, ask, building_text, house, sees


@pytest.fixture
def home(tmp_path: Path) -> Iterator[House]:
    yield from house(
        tmp_path, building_text("sqlite:///var/history.sqlite3", own={"west": "sqlite:///var/west.sqlite3"})
    )


def test_the_buildings_store_and_a_rooms_own_run_as_commands(home: House, tmp_path: Path) -> None:
    folder = home.folder
    logs = tmp_path / "building.log", tmp_path / "west.log"
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    processes = [
        subprocess.Popen(
            roomsense_command("agent", "history", "-d", str(folder), "--room", room),
            stdout=log.open("ab"),
            stderr=subprocess.STDOUT,
            cwd=elsewhere,
        )
        for room, log in zip(("building", "west"), logs, strict=True)
    ]
    try:
        app = home.session("east")
        sees(app, "lab/building/agents/history/main", timeout=60.0)
        sees(app, "lab/west/agents/history/main", timeout=60.0)
        walker = home.walker("cart", "east")
        sees(app, "lab/east/agents/object/cart")
        east = [walker.pose(10.0, 10.0 + i).seq for i in range(3)]
        walker.hand_over("west")
        west = [walker.pose(50.0, 10.0 + i).seq for i in range(3)]

        def trajectories() -> dict[str, list[int]]:
            replies = ask(app, "lab/*/history/objects/cart/trajectory")
            return {key.split("/")[1]: [row[4] for row in reply["rows"]] for key, reply in replies.items()}

        wait_for(lambda: trajectories().get("west") == west and trajectories().get("east") == east, 30.0, "stored")
        assert trajectories() == {"building": east, "east": east, "hall": [], "west": west}
    finally:
        terminate_all(processes)
    building_said, west_said = (log.read_text() for log in logs)
    assert "history agent main on lab/building, keeping rooms east, hall; answering lab/building/history/**," in (
        building_said
    )
    assert f"storing into sqlite:///{folder}/var/history.sqlite3" in building_said
    assert "history agent main on lab/west, keeping rooms west; answering lab/west/history/**" in west_said
    assert f"storing into sqlite:///{folder}/var/west.sqlite3" in west_said
    assert [p.returncode for p in processes] == [0, 0]
    assert not (elsewhere / "var").exists()


def test_a_store_for_a_room_the_buildings_store_keeps_is_refused_naming_the_remedy(home: House) -> None:
    done = subprocess.run(
        roomsense_command("agent", "history", "-d", str(home.folder), "--room", "east"),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr
    assert "room 'east' has no history of its own (no [rooms.history] in its [[rooms]] entry)" in done.stderr
    assert "roomsense agent history --room building" in done.stderr
    unnamed = subprocess.run(
        roomsense_command("agent", "history", "-d", str(home.folder)), capture_output=True, text=True, timeout=60
    )
    assert unnamed.returncode == 2 and "say which store with --room building" in unnamed.stderr
