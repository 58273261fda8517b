"""Federation is Zenoh's: rooms on routers of their own, linked to a building router, seen from any router.

Three in-process routers stand in for three hosts, each on a loopback address of its own: the building
router on 127.0.1.1, room east's on 127.0.2.1, room west's on 127.0.3.1 (each room's linked to the
building's). Each room runs its own context agent and one object agent, both connected to the room's
router, as real ``roomsense agent …`` processes. Plain Zenoh clients on every router see both rooms; a
room router closed and opened again on its endpoint links again by itself, its samples resume, and the
history store backfills what was published while it was away.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import zenoh

from roomsense.agents.runtime import open_router
from roomsense.agents.runtime.deployment import load_building
from roomsense.protocol.building import Building

from ...support.network import free_port, loopback_config
from ...support.processes import start_logged, terminate_all
from ...support.rooms import CARPET, cart, write_deployment
from ...support.waiting import eventually, wait_for

pytestmark = pytest.mark.slow

ROOMS = ("east", "west")
MOTION = "{ waypoints = [[80.0, 90.0, 0.0], [220.0, 90.0, 0.0]], speed_cm_s = 80.0, dwell_s = 0.0 }"


def building_text(building: str, rooms: dict[str, str], *, own_history: bool) -> str:
    """A building of site ``lab``: its router on ``building``, each room's on ``rooms[room]``, a cart ``cart-<room>``
    moving in and out of the room's ``stage`` zone; one history store for the building, or one per room."""
    text = f"""
site = "lab"
description = "a building of {len(rooms)} rooms"

[zenoh]
connect = ["{building}"]
router_listen = ["{building}"]

[history]
db = "sqlite:///var/history.sqlite3"

[kqml]
enabled = false

[agent]
scan_hz = 20.0
ring_size = 8192
"""
    for room, endpoint in rooms.items():
        history = f'\n[rooms.history]\ndb = "sqlite:///var/{room}-history.sqlite3"\n' if own_history else ""
        carpet = CARPET.replace("[[carpets]]", "[[rooms.carpets]]").replace('id = "main"', f'id = "{room}-carpet"')
        text += f"""
[[rooms]]
id = "{room}"
router_listen = ["{endpoint}"]

[rooms.kqml]
enabled = false
{history}{carpet}
{cart(f"cart-{room}", MOTION).replace("[[objects]]", "[[rooms.objects]]")}
[[rooms.zones]]
id = "stage"
polygon = [[0.0, 0.0], [150.0, 0.0], [150.0, 200.0], [0.0, 200.0]]
"""
    return text


def endpoints(count: int) -> list[str]:
    """``count`` router endpoints, each on a loopback address of its own (127.0.1.1, 127.0.2.1, …)."""
    return [f"tcp/127.0.{i + 1}.1:{free_port()}" for i in range(count)]


@dataclass
class Seen:
    """What a plain client subscribed to ``lab/**`` received: keys and decoded payloads, by room."""

    samples: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def __call__(self, sample: zenoh.Sample) -> None:
        try:
            payload = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self.lock:
            self.samples.append((str(sample.key_expr), payload))

    def of(self, room: str, stream: str) -> list[dict[str, Any]]:
        with self.lock:
            return [p for key, p in self.samples if key.startswith(f"lab/{room}/") and key.endswith(f"/{stream}")]


class Rooms:
    """The building's routers in this process and each room's agents as processes."""

    def __init__(self, folder: Path, building: Building, *, own_history: bool) -> None:
        self.folder = folder
        self.building = building
        self.own_history = own_history
        self.routers: dict[str, zenoh.Session] = {}
        self.processes: list[Any] = []

    def open_routers(self) -> None:
        self.routers["building"] = open_router(self.building.site_view())
        for room in ROOMS:
            self.routers[room] = open_router(self.building.room(room))

    def endpoint(self, router: str) -> str:
        view = self.building.site_view() if router == "building" else self.building.room(router)
        return view.zenoh.router_listen[0]

    def start_agents(self) -> None:
        d = str(self.folder)
        log = self.folder / "agents.log"
        building = self.endpoint("building")
        if self.own_history:
            for room in ROOMS:  # each room's store on another host: the building router's
                self.processes.append(
                    start_logged(log, "agent", "history", "-d", d, "--room", room, "--connect", building)
                )
        else:
            self.processes.append(start_logged(log, "agent", "history", "-d", d, "--room", "building"))
        for room in ROOMS:
            self.processes.append(start_logged(log, "agent", "context", "-d", d, "--room", room))
            self.processes.append(start_logged(log, "agent", "object", "-d", d, "--id", f"cart-{room}"))

    def client(self, router: str) -> zenoh.Session:
        return zenoh.open(loopback_config("client", connect=[self.endpoint(router)]))

    def log(self) -> str:
        path = self.folder / "agents.log"
        return path.read_text(errors="replace")[-4000:] if path.exists() else ""

    def close(self) -> None:
        terminate_all(self.processes)
        for name in ("west", "east", "building"):
            router = self.routers.pop(name, None)
            if router is not None:
                router.close()


def make_rooms(tmp_path: Path, *, own_history: bool) -> Rooms:
    building, east, west = endpoints(3)
    folder = write_deployment(
        tmp_path / "building",
        building_text(building, dict(zip(ROOMS, (east, west), strict=True)), own_history=own_history),
    )
    return Rooms(folder, load_building(folder), own_history=own_history)


@pytest.fixture(scope="module")
def running(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rooms]:
    """Both rooms running, each with its own history store (on the building router)."""
    rooms = make_rooms(tmp_path_factory.mktemp("federation"), own_history=True)
    try:
        rooms.open_routers()
        rooms.start_agents()
        with rooms.client("building") as app:
            for room in ROOMS:
                wait_for(
                    lambda room=room: objects(app, f"lab/{room}/context/objects"),
                    timeout=60,
                    what=f"room {room}'s context to know its cart\n{rooms.log()}",
                )
        yield rooms
    finally:
        rooms.close()


def objects(session: zenoh.Session, selector: str) -> list[str]:
    """The ids an ``…/context/objects`` or ``…/history/objects`` reply lists (none before it answers)."""
    for reply in session.get(selector, timeout=5.0):
        if reply.ok is not None:
            listed = json.loads(reply.ok.payload.to_bytes())
            return [item.get("id") or item.get("object") for item in listed]
    return []


@pytest.mark.parametrize("router", ["building", "east", "west"])
def test_a_client_of_any_router_sees_every_room_and_queries_it(running: Rooms, router: str) -> None:
    seen = Seen()
    with running.client(router) as app:
        subscriber = app.declare_subscriber("lab/**", seen)
        for room in ROOMS:
            wait_for(lambda room=room: seen.of(room, "pose"), timeout=20, what=f"{room}'s poses on {router}'s router")
            wait_for(lambda room=room: seen.of(room, "events"), timeout=30, what=f"{room}'s events on {router}'s")
            assert {p["object"] for p in seen.of(room, "pose")} == {f"cart-{room}"}
            assert objects(app, f"lab/{room}/context/objects") == [f"cart-{room}"]
            wait_for(
                lambda room=room: objects(app, f"lab/{room}/history/objects") == [f"cart-{room}"],
                timeout=20,
                what=f"{room}'s history to answer on {router}'s router",
            )
        wait_for(
            lambda: (
                {p["object"] for room in ROOMS for p in seen.of(room, "events") if p["type"].startswith("zone-")}
                == {"cart-east", "cart-west"}
            ),
            timeout=30,
            what=f"both rooms' zone events on {router}'s router",
        )
        subscriber.undeclare()


def test_a_client_of_one_room_gets_the_other_rooms_samples_through_the_routers(running: Rooms) -> None:
    seen = Seen()
    with running.client("east") as app:
        subscriber = app.declare_subscriber("lab/**", seen)
        wait_for(lambda: len(seen.of("west", "pose")) >= 10, timeout=20, what="west's poses at a client of east")
        subscriber.undeclare()
    poses = seen.of("west", "pose")
    assert {p["object"] for p in poses} == {"cart-west"}
    seqs = [p["seq"] for p in poses]
    assert seqs == sorted(seqs), "one publisher's samples arrive in order through two router hops"


def trajectory_seqs(session: zenoh.Session, room: str, object_id: str) -> set[int]:
    selector = f"lab/{room}/history/objects/{object_id}/trajectory?format=columns"
    for reply in session.get(selector, timeout=10.0):
        if reply.ok is not None:
            return set(json.loads(reply.ok.payload.to_bytes())["seq"])
    return set()


@pytest.mark.parametrize("own_history", [True, False], ids=["a-store-per-room", "the-buildings-store"])
def test_a_room_router_closed_and_opened_again_links_again_and_the_history_backfills(
    tmp_path: Path, own_history: bool
) -> None:
    rooms = make_rooms(tmp_path, own_history=own_history)
    seen = Seen()
    with ExitStack() as stack:
        stack.callback(rooms.close)
        rooms.open_routers()
        rooms.start_agents()
        app = stack.enter_context(rooms.client("east"))
        app.declare_subscriber("lab/**", seen)
        watcher = stack.enter_context(rooms.client("building"))
        wait_for(
            lambda: trajectory_seqs(watcher, "west", "cart-west"), timeout=60, what=f"west's history\n{rooms.log()}"
        )
        wait_for(lambda: seen.of("east", "pose") and seen.of("west", "pose"), timeout=20, what="both rooms at east")

        rooms.routers.pop("west").close()  # the link, west's agents and west's router are gone together
        with seen.lock:
            cut_at = len(seen.samples)
        stored_before = max(trajectory_seqs(watcher, "west", "cart-west"))
        east_before = len(seen.of("east", "pose"))
        wait_for(lambda: len(seen.of("east", "pose")) >= east_before + 30, timeout=20, what="time to pass at east")
        rooms.routers["west"] = open_router(rooms.building.room("west"))

        def west_again() -> list[int]:
            with seen.lock:
                later = seen.samples[cut_at:]
            return [p["seq"] for key, p in later if key.startswith("lab/west/") and key.endswith("/pose")]

        first_after = min(wait_for(west_again, timeout=30, what="west's poses again at a client of east"))
        missed = set()
        for reply in watcher.get(f"lab/west/objects/cart-west/state?since={stored_before}", timeout=10.0):
            assert reply.ok is not None
            state = json.loads(reply.ok.payload.to_bytes())
            assert state["complete"], "the ring still holds everything after the cut"
            missed = {m["seq"] for m in state["messages"] if m["type"] == "pose" and m["seq"] < first_after}
        assert missed, "the object published while its router was away"
        wait_for(
            lambda: missed <= trajectory_seqs(watcher, "west", "cart-west"),
            timeout=30,
            what=f"the history to backfill west's {len(missed)} poses of the gap\n{rooms.log()}",
        )


def test_room_routers_started_before_the_building_router_link_when_it_comes_and_again_after_it_restarts(
    tmp_path: Path,
) -> None:
    rooms = make_rooms(tmp_path, own_history=False)
    building = rooms.building
    got: list[str] = []
    with ExitStack() as stack:
        stack.enter_context(open_router(building.room("east")))  # nothing to link to yet: they open all the same
        stack.enter_context(open_router(building.room("west")))
        hub = open_router(building.site_view())
        stack.callback(lambda: hub.close())
        east = stack.enter_context(rooms.client("east"))
        west = stack.enter_context(rooms.client("west"))
        west.declare_subscriber("lab/east/**", lambda sample: got.append(sample.payload.to_string()))

        def arrives(text: str) -> bool:
            east.put("lab/east/probe", text)
            return text in got

        wait_for(lambda: arrives("linked"), timeout=45, what="east → building → west once the building router is up")
        hub.close()
        probes = iter(range(1_000_000))

        def cut() -> bool:  # a probe that does not come through within half a second: the rooms saw it go
            text = f"gone {next(probes)}"
            east.put("lab/east/probe", text)
            return not eventually(lambda: text in got, timeout=0.5)

        # A restart takes a moment: the room routers notice the building router is gone before it is back (a
        # reopening within the same millisecond races their own reconnection, which is not what a restart is).
        wait_for(cut, timeout=45, what="east → west cut while the building router is down")
        hub = open_router(building.site_view())
        wait_for(lambda: arrives("linked again"), timeout=45, what="east → west after the building router restarted")
