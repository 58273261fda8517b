"""An object carried from one room of a building to another: handed over on its first pose on the other carpet.

Three real routers (the building's and one per room, each on a loopback address of its own), both rooms'
context agents and the object's agent over simulated readers, connected to its own room's router. A
plain client of the building router sees every sample; another one keeps asking both contexts.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import Any

import pytest
import zenoh

from roomsense.agents.context.agent import ContextAgent
from roomsense.agents.object.build import build_object_agent
from roomsense.agents.runtime import open_router, open_session
from roomsense.protocol import codec
from roomsense.protocol.building import Building, parse_building
from roomsense.protocol.messages import AnyMessage, Pose

from ...support.network import free_port, loopback_config
from ...support.rooms import CARPET, cart
from ...support.waiting import wait_for

pytestmark = pytest.mark.slow

WALK = (
    '{ route = "waypoints", waypoints = [[150.0, 90.0, 0.0], [60.0, 60.0, 0.0]], carpets = ["main", "hall-carpet"],'
    " dwell_s = 2.5, speed_cm_s = 100.0, miss = 0.0, neighbour = 0.0 }"
)
"""2.5 s on the smart room's carpet, carried through the door for about 1 s, 2.5 s in the hall, and back."""


def building_text(building: str, smart_room: str, hall: str) -> str:
    return f"""
site = "lab"
[zenoh]
router_listen = ["{building}"]
connect = ["{building}"]

[[rooms]]
id = "smart-room"
router_listen = ["{smart_room}"]
kqml = {{ enabled = false }}
{CARPET.replace("[[carpets]]", "[[rooms.carpets]]")}
{cart("walker", WALK).replace("[[objects]]", "[[rooms.objects]]")}
carpet = "main"

[[rooms]]
id = "hall"
router_listen = ["{hall}"]
kqml = {{ enabled = false }}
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
layout = {{ pattern = "checkerboard", parity = 0 }}
"""


@dataclass
class Seen:
    """What the building's plain client saw, in arrival order: (monotonic time, key, message)."""

    samples: list[tuple[float, str, Any]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if "/agents/" in key:
            return
        message = codec.decode(sample.payload.to_bytes(), AnyMessage, codec.format_of(str(sample.encoding)))
        with self.lock:
            self.samples.append((time.monotonic(), key, message))

    def of(self, key_part: str, kind: str | None = None) -> list[tuple[float, str, Any]]:
        with self.lock:
            found = list(self.samples)
        return [
            s
            for s in found
            if key_part in s[1] and (kind is None or s[2].__struct_config__.tag == kind) and s[2].object == "walker"
        ]


@dataclass
class Room:
    building: Building
    seen: Seen
    client: zenoh.Session
    contexts: dict[str, ContextAgent]
    both: list[float]
    """Times a context query found the walker in both rooms at once."""


def _ids(session: zenoh.Session, room: str) -> set[str]:
    replies = list(session.get(f"lab/{room}/context/objects", timeout=5.0))
    assert len(replies) == 1 and replies[0].ok is not None, f"the context of {room} answers"
    return {view["id"] for view in json.loads(replies[0].ok.payload.to_bytes())}


@pytest.fixture
def building_with_walker() -> Iterator[Room]:
    endpoints = [f"tcp/127.0.{n}.1:{free_port()}" for n in (3, 1, 2)]
    building = parse_building(building_text(*endpoints), source="test building")
    stop = threading.Event()
    with ExitStack() as stack:
        stack.enter_context(open_router(building.site_view()))
        views = {room: building.room(room) for room in ("smart-room", "hall")}
        for view in views.values():
            stack.enter_context(open_router(view))
        client = stack.enter_context(zenoh.open(loopback_config("client", connect=[endpoints[0]])))
        seen = Seen()
        client.declare_subscriber("lab/**", seen.on_sample)
        contexts: dict[str, ContextAgent] = {}
        threads: list[threading.Thread] = []
        for room, view in views.items():
            agent = ContextAgent(view, rebuild_timeout_s=0.5)
            agent.start(stack.enter_context(open_session(view)))
            stack.callback(agent.close)
            thread = threading.Thread(target=agent.run, args=(stop,), daemon=True, name=f"context-{room}")
            thread.start()
            threads.append(thread)
            contexts[room] = agent
        for room in views:  # both contexts answer through the routers before the walker starts
            wait_for(lambda room=room: _answers(client, room), what=f"the context of {room} to answer")
        both: list[float] = []
        asking = threading.Thread(target=_ask_both, args=(client, both, stop), daemon=True)
        asking.start()
        walker = build_object_agent(views["smart-room"], "walker")
        walker.start(stack.enter_context(open_session(views["smart-room"])))
        stack.callback(walker.close)
        scan = threading.Thread(target=walker.run, args=(stop,), daemon=True, name="walker")
        scan.start()
        try:
            yield Room(building, seen, client, contexts, both)
        finally:
            stop.set()
            for thread in (scan, asking, *threads):
                thread.join(10)


def _answers(client: zenoh.Session, room: str) -> bool:
    return any(reply.ok is not None for reply in client.get(f"lab/{room}/context/stats", timeout=2.0))


def _ask_both(client: zenoh.Session, both: list[float], stop: threading.Event) -> None:
    """Ask the hall, then the smart room, over and over: the walker found in the hall must be gone from the room.

    (It goes from the smart room to the hall first, so a later answer of the room that still holds it would
    show it in two rooms at once; the way back is judged by the events' order.)
    """
    while not stop.is_set():
        try:
            in_hall = "walker" in _ids(client, "hall")
            if in_hall and "walker" in _ids(client, "smart-room"):
                both.append(time.monotonic())
            if in_hall:
                return
        except AssertionError:
            if stop.is_set():
                return
            raise


def test_an_object_carried_to_another_room_is_handed_over(building_with_walker: Room) -> None:
    room = building_with_walker
    seen = room.seen
    entered = wait_for(lambda: seen.of("lab/hall/context/events", "object-entered-room"), 20.0, what="entering")
    left = seen.of("lab/smart-room/context/events", "object-left-room")
    assert len(left) == 1 and left[0][2].to_room == "hall"
    assert len(entered) == 1 and entered[0][2].from_room == "smart-room"

    # The order: the agent leaves the room, the room lets it go, then the agent speaks in the hall.
    leaving = seen.of("lab/smart-room/objects/walker/events", "object-leaving")
    entering = seen.of("lab/hall/objects/walker/events", "object-entering")
    first_pose = seen.of("lab/hall/objects/walker/pose")[0]
    assert len(leaving) == 1 and leaving[0][2].to_room == "hall" and len(entering) == 1
    assert leaving[0][0] <= left[0][0] <= entering[0][0] <= first_pose[0] <= entered[0][0]
    named = entered[0][2].pose  # the first pose in the hall (it may have come riding on object-appeared)
    assert (named.hlc, named.x, named.y, named.room) == (first_pose[2].hlc, first_pose[2].x, first_pose[2].y, "hall")
    assert first_pose[2].room == "hall"

    # Its numbers run on from the smart room into the hall, one by one.
    assert entering[0][2].seq == leaving[0][2].seq + 1 and first_pose[2].seq == entering[0][2].seq + 1
    mine = [s for s in seen.of("/objects/walker/") if s[0] <= first_pose[0]]
    seqs = sorted(s[2].seq for s in mine)
    assert seqs == list(range(seqs[0], seqs[-1] + 1)), "no number lost or repeated across the rooms"
    for _, key, message in mine:  # every message under the prefix of the room it was made in
        if isinstance(message, Pose):
            assert key.startswith(f"lab/{message.room}/"), (key, message.room)

    # Its token and its state queryable moved with it.
    client = room.client
    assert wait_for(lambda: not _held(client, "lab/smart-room/agents/object/walker"), what="the old token to go")
    assert _held(client, "lab/hall/agents/object/walker")
    replies = [r.ok for r in client.get("lab/*/objects/walker/state", timeout=5.0) if r.ok is not None]
    assert [str(r.key_expr) for r in replies] == ["lab/hall/objects/walker/state"]
    assert json.loads(replies[0].payload.to_bytes())["room"] == "hall"

    # The smart room let it go without losing it; the hall took it in without refusing anything.
    assert not seen.of("lab/smart-room/context/events", "object-lost")
    stats = _get(client, "lab/hall/context/stats")
    assert stats["rooms"] == {"left": 0, "entered": 1} and stats["garbage"] == {} and stats["conflicts"] == {}
    assert _get(client, "lab/smart-room/context/stats")["rooms"] == {"left": 1, "entered": 0}
    assert "walker" not in _ids(client, "smart-room") and "walker" in _ids(client, "hall")
    assert room.both == [], "no context query found the walker in both rooms"

    # A context of the hall that starts now rebuilds it from the walker's ring: in the hall, at its hall pose.
    hall = room.building.room("hall")
    with open_session(hall) as session, ContextAgent(hall, agent_id="later").start(session) as later:
        assert later.rebuild() == 1
        rebuilt = later.query(["objects", "walker"], {})
    assert rebuilt["alive"] is True and rebuilt["pose"].room == "hall"

    # And back: the hall lets it go before the smart room hears from it again.
    back = wait_for(lambda: seen.of("lab/smart-room/context/events", "object-entered-room"), 20.0, what="return")
    let_go = seen.of("lab/hall/context/events", "object-left-room")
    assert len(let_go) == 1 and let_go[0][2].to_room == "smart-room" and back[0][2].from_room == "hall"
    again = [s for s in seen.of("lab/smart-room/objects/walker/") if s[0] > first_pose[0]]
    assert let_go[0][0] <= again[0][0] and again[0][2].__struct_config__.tag == "object-entering"
    assert not seen.of("lab/hall/context/events", "object-lost")


def _held(client: zenoh.Session, key: str) -> bool:
    return any(reply.ok is not None for reply in client.liveliness().get(key, timeout=2.0))


def _get(client: zenoh.Session, selector: str) -> Any:
    replies = [reply.ok for reply in client.get(selector, timeout=5.0) if reply.ok is not None]
    assert len(replies) == 1, selector
    return json.loads(replies[0].payload.to_bytes())
