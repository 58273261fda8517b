"""An object id is live once: a second agent with a live one's id is refused, naming the token it found."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from ...support.processes import kill_if_running, roomsense_command, start_logged
from ...support.rooms import cart_room, write_deployment
from ...support.waiting import wait_for

STILL = '{ route = "static", waypoints = [[120.0, 90.0, 0.0]], miss = 0.0, neighbour = 0.0 }'


@pytest.mark.slow
def test_a_second_agent_for_a_live_object_exits_with_the_reason(tmp_path: Path, zenoh_endpoint: str) -> None:
    folder = write_deployment(tmp_path / "room", cart_room(STILL))
    log = tmp_path / "first.log"
    first = start_logged(log, "agent", "object", "-d", str(folder), "--id", "cart", "--connect", zenoh_endpoint)
    try:
        wait_for(lambda: log.exists() and "object agent cart on lab/test" in log.read_text(), timeout=30, what="first")
        second = subprocess.run(
            roomsense_command("agent", "object", "-d", str(folder), "--id", "cart", "--connect", zenoh_endpoint),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert first.poll() is None  # the first one goes on
    finally:
        kill_if_running(first)
    assert second.returncode == 2
    assert "another agent holds lab/test/agents/object/cart; waiting up to 12 s" in second.stderr
    assert "roomsense: error: object cart is live already: lab/test/agents/object/cart is held by another agent" in (
        second.stderr
    )
    assert "stop that one first, or give this one another id" in second.stderr
