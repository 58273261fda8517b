"""``roomsense agent building`` as a process: the building's context over its router, and KQML on its port."""

from __future__ import annotations

import asyncio
import json
import signal
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from roomsense.agents.cli import build_parser
from roomsense.agents.cli.agent_building import kqml_address
from roomsense.agents.runtime import open_router, open_session
from roomsense.agents.runtime.deployment import load_building
from roomsense.agents.runtime.errors import UsageError
from roomsense.kqml.client import KqmlClient
from roomsense.kqml.errors import TransportError
from roomsense.protocol.building import Building

from ...support.network import free_port
from ...support.processes import kill_if_running, roomsense_command, start_logged
from ...support.replies import get_json
from ...support.rooms import carpet_room, write_deployment
from ...support.waiting import wait_for
from ..building.house import Carrier, building_text


@pytest.fixture
def building_dir(tmp_path: Path) -> Path:
    return write_deployment(tmp_path / "building", building_text(*(free_port() for _ in range(4))))


@pytest.fixture
def building(building_dir: Path) -> Iterator[Building]:
    found = load_building(building_dir)
    with open_router(found.site_view()), open_router(found.room("east")), open_router(found.room("west")):
        yield found


async def ask_when_up(port: int, pattern: str, timeout: float = 30.0) -> Any:
    deadline = asyncio.get_running_loop().time() + timeout
    while True:
        try:
            async with KqmlClient("127.0.0.1", port, name="cli-test", timeout=2.0) as kqml:
                return await kqml.ask_all(pattern)
        except (TransportError, OSError):
            if asyncio.get_running_loop().time() > deadline:
                raise
            await asyncio.sleep(0.1)


def test_the_building_agent_process_answers_over_zenoh_and_kqml(
    tmp_path: Path, building_dir: Path, building: Building
) -> None:
    east, west = open_session(building.room("east"), wait_s=10.0), open_session(building.room("west"), wait_s=10.0)
    stand, tv = Carrier(east, "lab", "stand"), Carrier(west, "lab", "tv")
    port = free_port()
    log = tmp_path / "building.log"
    process = start_logged(log, "agent", "building", "-d", str(building_dir), "--kqml", f"127.0.0.1:{port}")
    try:
        stand.enter("east")
        tv.enter("west")
        stand.pose("east", 100.0, 50.0, 90.0)
        tv.pose("west", 300.0, 40.0)  # while the agent starts: its rebuild or its subscriptions find them

        def rooms() -> Any:
            replies = [r for r in west.get("lab/building/context/rooms", timeout=2.0) if r.ok is not None]
            return replies and get_json(west, "lab/building/context/rooms")

        found = wait_for(rooms, 60.0, "the building agent's answer")
        assert found == {"east": ["stand"], "west": ["tv"], "attic": []}
        facts = asyncio.run(ask_when_up(port, "(in-room ?o ?r)"))
        assert facts == [("in-room", "stand", "east"), ("in-room", "tv", "west")]
        asked = subprocess.run(
            roomsense_command(
                "query", "-d", str(building_dir), "--room", "building", "context", "where", "object=tv", "--compact"
            ),
            capture_output=True,
            timeout=60,
        )
        assert asked.returncode == 0, asked.stderr
        reply = json.loads(asked.stdout)
        assert reply["key"] == "lab/building/context/where" and reply["value"]["room"] == "west"
        kqml = subprocess.run(
            roomsense_command("kqml", "--port", str(port), "(ask-if :content (in-room tv west))"),
            capture_output=True,
            timeout=60,
        )
        assert kqml.returncode == 0 and b":content true)" in kqml.stdout, kqml
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=15.0) == 0, log.read_text()
        said = log.read_text()
        assert f"roomsense deployment {building_dir} (lab/building); zenoh " in said
        assert "roomsense building context agent main on lab/building, following rooms east, west, attic" in said
        assert f"KQML on 127.0.0.1:{port}" in said
    finally:
        kill_if_running(process)
        for carrier in (stand, tv):
            carrier.close()
        west.close()
        east.close()


def test_command_line_checks(tmp_path: Path, building_dir: Path) -> None:
    parser = build_parser()
    building = load_building(building_dir)

    def address(*flags: str, of: Building = building) -> tuple[str, int] | None:
        return kqml_address(parser.parse_args(["agent", "building", *flags]), of)

    assert address() == ("127.0.0.1", building.kqml.port)  # the building's [kqml]
    assert address("--kqml", "127.0.0.1:7010") == ("127.0.0.1", 7010)
    assert address("--no-kqml") is None
    with pytest.raises(UsageError, match="--kqml '6210' must be HOST:PORT"):
        address("--kqml", "6210")
    room = load_building(write_deployment(tmp_path / "room", carpet_room()))  # a single room: a building of one
    assert room.room_ids == ("test",) and address(of=room) == ("127.0.0.1", 6210)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["agent", "building", "--kqml", "h:1", "--no-kqml"])
