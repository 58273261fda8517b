"""Agents on other hosts: every endpoint from the deployment or a flag, nothing from the working directory.

Each router runs as its own ``roomsense router`` process on a loopback address of its own (the building's
on 127.0.1.1, room east's on 127.0.2.1, room west's on 127.0.3.1), and each agent is started from a folder
of its own, finding the deployment by ``-d`` or by ``ROOMSENSE_DEPLOYMENT``, as it would on another machine.
Nothing here listens on or connects to 127.0.0.1.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest
import zenoh

from ...support.network import loopback_config
from ...support.processes import roomsense_command, terminate_all
from ...support.rooms import write_deployment
from ...support.waiting import wait_for
from .test_federation import Seen, building_text, endpoints, objects

pytestmark = pytest.mark.slow


class Host:
    """A folder standing in for another machine: processes started there run in it, logging into it."""

    def __init__(self, folder: Path, **env: str) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        self.folder = folder
        self.env = {name: value for name, value in os.environ.items() if name != "ROOMSENSE_DEPLOYMENT"}
        self.env.update(PYTHONUNBUFFERED="1", **env)
        self.processes: list[subprocess.Popen[bytes]] = []
        self.log = folder / "host.log"

    def run(self, *args: str) -> subprocess.Popen[bytes]:
        process = subprocess.Popen(
            roomsense_command(*args),
            cwd=self.folder,
            env=self.env,
            stdout=self.log.open("ab"),
            stderr=subprocess.STDOUT,
        )
        self.processes.append(process)
        return process

    def said(self, pattern: str) -> str | None:
        text = self.log.read_text(errors="replace") if self.log.exists() else ""
        found = re.search(pattern, text, re.MULTILINE)
        return found.group(0) if found else None

    def output(self) -> str:
        return self.log.read_text(errors="replace")[-3000:] if self.log.exists() else ""


def test_routers_and_agents_on_hosts_of_their_own(tmp_path: Path) -> None:
    building_endpoint, east, west = endpoints(3)
    text = building_text(building_endpoint, {"east": east, "west": west}, own_history=False)
    assert "127.0.0.1" not in text
    folder = write_deployment(tmp_path / "share" / "building", text)
    hosts = {
        "east": Host(tmp_path / "east-host"),
        "west": Host(tmp_path / "west-host", ROOMSENSE_DEPLOYMENT=str(folder)),
        "building": Host(tmp_path / "building-host", ROOMSENSE_DEPLOYMENT=str(folder)),
        "cart": Host(tmp_path / "cart-computer"),
    }
    try:
        # the room routers first: their links to the building router are retried until it is up
        hosts["east"].run("router", "-d", str(folder), "--room", "east")
        hosts["west"].run("router", "--room", "west")
        for room, endpoint in (("east", east), ("west", west)):
            said = wait_for(
                lambda r=room: hosts[r].said(rf"^roomsense router \w+ of room {r} \(lab\) on .*$"),
                timeout=30,
                what=f"{room}'s router\n{hosts[room].output()}",
            )
            assert f"on {endpoint}, linked to {building_endpoint} (retried until they answer)" in str(said), said
        hosts["building"].run("router")
        said = wait_for(
            lambda: hosts["building"].said(r"^roomsense router \w+ of the building \(lab\) on .*$"),
            timeout=30,
            what=f"the building router\n{hosts['building'].output()}",
        )
        assert f"on {building_endpoint} (Ctrl-C stops)" in str(said) and "linked" not in str(said), said

        # east's context on its own host; the cart's agent on the cart's own computer, given its router
        hosts["east"].run("agent", "context", "-d", str(folder), "--room", "east")
        hosts["cart"].run("agent", "object", "-d", str(folder), "--id", "cart-east", "--connect", east)
        seen = Seen()
        with zenoh.open(loopback_config("client", connect=[west])) as app:  # an app of the other room
            subscriber = app.declare_subscriber("lab/**", seen)
            wait_for(
                lambda: len(seen.of("east", "pose")) >= 5, timeout=60, what=f"east's poses\n{hosts['cart'].output()}"
            )
            wait_for(
                lambda: objects(app, "lab/east/context/objects") == ["cart-east"],
                timeout=30,
                what=f"east's context from west's router\n{hosts['east'].output()}",
            )
            subscriber.undeclare()
        opened = hosts["cart"].said(r"^roomsense deployment .*$")
        assert opened and f"{folder} (lab/east)" in opened and f"via {east} to router" in opened, opened
        assert not (hosts["cart"].folder / "var").exists() and not (hosts["east"].folder / "var").exists()
    finally:
        for host in ("cart", "east", "west", "building"):
            terminate_all(hosts[host].processes)
    for host in hosts.values():
        assert all(p.returncode == 0 for p in host.processes), host.output()


def test_an_object_agent_is_told_its_router_by_flag_or_by_the_deployment(tmp_path: Path) -> None:
    building_endpoint, east, west = endpoints(3)
    folder = write_deployment(
        tmp_path / "building", building_text(building_endpoint, {"east": east, "west": west}, own_history=False)
    )
    cart = Host(tmp_path / "cart-computer", ROOMSENSE_DEPLOYMENT=str(folder))
    done = subprocess.run(
        roomsense_command("agent", "object", "--id", "cart-west", "--wait", "0", "--duration", "1"),
        cwd=cart.folder,
        env=cart.env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr
    assert f"no router accepted it on {west}" in done.stderr, done.stderr  # west's router, from the deployment
    assert "--connect" in done.stderr
