"""``roomsense up`` of a building: its routers in one process, every room's agents on their own room's router.

``deployments/building`` is copied with every router and KQML facilitator moved to a loopback address of
its own (the building on 127.0.1.1, the rooms on 127.0.2.1, 127.0.3.1, 127.0.4.1) and a free port, and run
from another working directory, as an operator would run it on hosts of their own.
"""

from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh

from roomsense.agents.cli.up import Stage, building_commands
from roomsense.agents.runtime.deployment import load_building
from roomsense.protocol.building import Building

from ...support.network import free_port, loopback_config
from ...support.waiting import wait_for

ROOT = Path(__file__).resolve().parents[3]
BUILDING = ROOT / "deployments" / "building"
DEMOS = ("smart-room", "e-playground", "tag-grid")
ENDPOINT = re.compile(r"tcp/127\.0\.0\.1:(\d+)")
KQML = re.compile(r'^host = "127\.0\.0\.1"\nport = (\d+)', re.MULTILINE)
STARTED = re.compile(r"^\[up\] started (\S+) \(pid (\d+)\)")
ROUTER = re.compile(r"^\[up\] (?:room (\S+): router|(building) router) (\w+) on ([^\s,]+)")


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rpartition(")")[2].split()[0] not in ("Z", "X")


def copy_building(into: Path) -> Path:
    """``deployments/building`` in ``into``: the building router on 127.0.1.1, room n's on 127.0.(n+1).1, free ports."""
    text = (BUILDING / "deployment.toml").read_text()
    ports = sorted({int(port) for port in ENDPOINT.findall(text)})  # 7450 the building's, 7451… the rooms'
    hosts = {port: f"127.0.{i + 1}.1" for i, port in enumerate(ports)}
    moved = {port: free_port() for port in ports}
    text = ENDPOINT.sub(lambda match: f"tcp/{hosts[int(match[1])]}:{moved[int(match[1])]}", text)
    kqml_ports = sorted({int(port) for port in KQML.findall(text)})  # 6210 the building's, 6211… the rooms'
    kqml_hosts = {port: f"127.0.{i + 1}.1" for i, port in enumerate(kqml_ports)}
    kqml_moved = {port: free_port() for port in kqml_ports}
    text = KQML.sub(lambda m: f'host = "{kqml_hosts[int(m[1])]}"\nport = {kqml_moved[int(m[1])]}', text)
    assert not [line for line in text.splitlines() if "127.0.0.1" in line.split("#", 1)[0]], "no 127.0.0.1 is left"
    folder = into / "building"
    folder.mkdir(parents=True)
    (folder / "deployment.toml").write_text(text)
    return folder


class Up:
    """``roomsense up FOLDER`` run from another working directory, its output gathered line by line."""

    def __init__(self, folder: Path, cwd: Path, *extra: str) -> None:
        cwd.mkdir(parents=True, exist_ok=True)
        self.lines: list[str] = []
        self.process = subprocess.Popen(
            [sys.executable, "-m", "roomsense.agents", "up", str(folder), "--web-port", "0", *extra],
            cwd=cwd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line.rstrip("\n"))

    def children(self) -> dict[str, int]:
        return {m[1]: int(m[2]) for line in list(self.lines) if (m := STARTED.match(line))}

    def routers(self) -> dict[str, tuple[str, str]]:
        """Router name (a room, or ``building``) → (its Zenoh id, its endpoint), as ``up`` said them."""
        return {(m[1] or m[2]): (m[3], m[4]) for line in list(self.lines) if (m := ROUTER.match(line))}

    def saw(self, pattern: str) -> bool:
        return any(re.search(pattern, line) for line in list(self.lines))

    def output(self) -> str:
        return "\n".join(self.lines[-60:])


def test_the_building_has_three_rooms_on_ports_of_their_own() -> None:
    building = load_building(BUILDING)
    assert building.room_ids == ("smart-room", "playground", "tag-grid")
    smart, play, grid = (building.room(room) for room in building.room_ids)
    assert [o.id for o in smart.objects] == ["stand", "tv", "board-1", "board-2", "cart"] and smart.zones
    assert [c.id for c in smart.carpets if c.room == "smart-room"] == ["main"]
    assert [c.id for c in smart.carpets if c.room == "playground"] == ["playground-mat"]  # where the cart goes
    assert [(f.id, f.tiles) for f in play.floors] == [("playground", 12)]
    assert [g.id for g in grid.tag_grids] == ["floor"] and len(grid.terminals) == 3
    routers = [building.site_view().zenoh.router_listen[0]] + [
        building.room(r).zenoh.router_listen[0] for r in building.room_ids
    ]
    assert routers == [f"tcp/127.0.0.1:{port}" for port in (7450, 7451, 7452, 7453)]
    for room in building.room_ids:  # each room's router links to the building router, its agents connect to it
        view = building.room(room)
        assert view.zenoh.router_connect == ("tcp/127.0.0.1:7450",)
        assert view.zenoh.connect == view.zenoh.router_listen
    assert [building.kqml.port] + [building.room(r).kqml.port for r in building.room_ids] == [6210, 6211, 6212, 6213]
    assert all(room.history is None for room in building.rooms), "one history store for the building"
    demos = [load_building(ROOT / "deployments" / demo) for demo in DEMOS]
    taken = {e for demo in demos for room in demo.rooms for e in room.router_listen}
    taken_kqml = {room.kqml.port for demo in demos for room in demo.rooms}
    assert not taken & set(routers) and not taken_kqml & {6210, 6211, 6212, 6213}


def test_single_room_flags_are_refused_for_a_building_naming_why(tmp_path: Path) -> None:
    for flags in (["--listen", "tcp/127.0.1.1:7000"], ["--connect", "tcp/127.0.1.1:7000"], ["--kqml-port", "7001"]):
        done = subprocess.run(
            [sys.executable, "-m", "roomsense.agents", "up", str(BUILDING), *flags],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 2, done.stderr
        assert f"{flags[0]} is for a single room; {BUILDING} is a building" in done.stderr, done.stderr
        assert "deployment.toml" in done.stderr and not list(tmp_path.iterdir())


def context_objects(session: zenoh.Session, room: str) -> list[str]:
    for reply in session.get(f"lab/{room}/context/objects", timeout=5.0):
        if reply.ok is not None:
            return sorted(item["id"] for item in json.loads(reply.ok.payload.to_bytes()))
    return []


def history_objects(session: zenoh.Session, room: str) -> list[str]:
    for reply in session.get(f"lab/{room}/history/objects", timeout=5.0):
        if reply.ok is not None:
            return sorted(item["object"] for item in json.loads(reply.ok.payload.to_bytes()))
    return []


def connects(host_port: tuple[str, int]) -> bool:
    try:
        with socket.create_connection(host_port, timeout=2.0):
            return True
    except OSError:
        return False


@pytest.mark.slow
def test_up_runs_the_building_each_room_on_its_own_router_and_stops_in_order(tmp_path: Path) -> None:
    folder = copy_building(tmp_path / "site")
    building: Building = load_building(folder)
    up = Up(folder, tmp_path / "elsewhere")
    try:
        assert wait_for(lambda: up.saw(r"^\[up\] logs in "), timeout=60, what=f"up to start\n{up.output()}")
        routers = up.routers()
        assert set(routers) == {"building", "smart-room", "playground", "tag-grid"}, up.output()
        building_router = building.site_view().zenoh.router_listen[0]
        assert routers["building"][1] == building_router
        for room in building.room_ids:
            assert routers[room][1] == building.room(room).zenoh.router_listen[0]
            assert up.saw(rf"^\[up\] room {room}: router \w+ on \S+, linked to {building_router}$"), up.output()
        children = up.children()
        objects = {f"smart-room-object-{o}" for o in ("stand", "tv", "board-1", "board-2")}
        rooms = {f"{room}-context" for room in building.room_ids}
        servers = {"playground-floor-playground", "tag-grid-location", "tag-grid-terminals", "building-history"}
        assert objects | rooms | servers <= set(children), sorted(children)
        assert "building-context" in children or up.saw("no `roomsense agent building`")

        with zenoh.open(loopback_config("client", connect=[building_router])) as app:
            expected = {
                "smart-room": ["board-1", "board-2", "stand", "tv"],
                "tag-grid": ["phone-1", "phone-2", "tablet"],
            }
            for room, ids in expected.items():
                wait_for(lambda r=room, i=ids: context_objects(app, r) == i, timeout=60, what=f"{room}'s context")
            wait_for(
                lambda: set(expected["smart-room"]) <= set(history_objects(app, "smart-room")),
                timeout=30,
                what="the building's history store to keep the smart room",
            )
        for room in building.room_ids:
            kqml = building.room(room).kqml
            assert connects((kqml.host, kqml.port)), f"{room}'s KQML facilitator on {kqml.host}:{kqml.port}"
        for room in building.room_ids:  # every room's events printed, with the room's name
            wait_for(lambda r=room: up.saw(rf"^\d\d:\d\d:\d\d\.\d{{3}}  {r}/\S+ +[a-z-]+"), timeout=30, what=room)

        log_dir = folder / "var" / "log"
        for name in objects:  # every object on its own room's router, never another's
            first = (log_dir / f"{name}.log").read_text().splitlines()[0]
            endpoint = building.room("smart-room").zenoh.connect[0]
            assert f"via {endpoint} to router {routers['smart-room'][0]}" in first, first
        for name in ("tag-grid-terminals", "tag-grid-context"):
            first = (log_dir / f"{name}.log").read_text().splitlines()[0]
            assert f"to router {routers['tag-grid'][0]}" in first, first
        first = (log_dir / "building-history.log").read_text().splitlines()[0]
        assert f"to router {routers['building'][0]}" in first, first

        up.process.send_signal(signal.SIGINT)
        assert up.process.wait(90) == 0, up.output()
        up.reader.join(5)
    finally:
        if up.process.poll() is None:
            up.process.kill()
            up.process.wait(10)
    stops = [line for line in up.lines if line.startswith("[up] stopping")]
    order = [
        "object agents", "floor agents", "context agents", "history stores", "page", "room routers", "building router",
    ]  # fmt: skip
    assert [next(i for i, what in enumerate(order) if what in line) for line in stops] == list(range(len(order))), stops
    assert up.lines[-1] == "[up] stopped"
    assert not [name for name, pid in children.items() if alive(pid)]
    assert {f"{name}.log" for name in children} <= {p.name for p in (folder / "var" / "log").iterdir()}
    assert (folder / "var" / "history.sqlite3").exists()
    assert not (tmp_path / "elsewhere" / "var").exists(), "nothing is written where up was started"


def test_every_child_of_a_building_is_told_its_room_and_its_own_rooms_router(tmp_path: Path) -> None:
    text = (BUILDING / "deployment.toml").read_text()
    own = text.replace(
        '[rooms.kqml]\nhost = "127.0.0.1"\nport = 6213',
        '[rooms.kqml]\nhost = "127.0.0.1"\nport = 6213\n\n[rooms.history]\ndb = "sqlite:///var/tag-grid.sqlite3"',
    )
    assert own != text
    (tmp_path / "deployment.toml").write_text(own)
    building = load_building(tmp_path)
    for building_agent in (True, False):
        children = {
            c.name: c for c in building_commands(building, "B", db=None, verbose=0, building_agent=building_agent)
        }
        assert ("building-context" in children) is building_agent
        history = children["building-history"]
        assert history.stage is Stage.HISTORY and history.args[1:] == [
            "agent",
            "history",
            "--deployment",
            "B",
            "--room",
            "building",
            "--connect",
            "tcp/127.0.0.1:7450",
        ]
        assert children["tag-grid-history"].args[1:] == [
            "agent",
            "history",
            "--deployment",
            "B",
            "--room",
            "tag-grid",
            "--connect",
            "tcp/127.0.0.1:7453",
        ]
        for room, port in (("smart-room", 7451), ("playground", 7452), ("tag-grid", 7453)):
            mine = [c for name, c in children.items() if name.startswith(f"{room}-")]
            assert mine, room
            for child in mine:
                at = child.args.index("--connect")
                assert child.args[at + 1] == f"tcp/127.0.0.1:{port}" and child.args.count("--connect") == 1, child
                assert child.args[child.args.index("--room") + 1] == room, child
        stages = {name: c.stage for name, c in children.items()}
        assert stages["smart-room-object-tv"] is Stage.PRODUCERS and stages["tag-grid-terminals"] is Stage.PRODUCERS
        assert stages["playground-floor-playground"] is Stage.SERVERS and stages["tag-grid-location"] is Stage.SERVERS
        assert stages["smart-room-context"] is Stage.CONTEXT
