"""The object agent's side of a handover, step by step: scans handed in by the test, a real router, no context."""

from __future__ import annotations

import json
import logging
import threading

import msgspec
import pytest
import zenoh

from roomsense.agents.object.agent import ObjectAgent
from roomsense.agents.runtime import open_session, stamp
from roomsense.protocol import codec
from roomsense.protocol.building import parse_building
from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.messages import AnyMessage, ObjectAppeared, ObjectEntering, ObjectLeaving, Pose, Scan, TagRead

from ...support.network import loopback_config
from ...support.rooms import CARPET, carpet_room, cart
from ...support.waiting import wait_for

BUILDING = f"""
site = "lab"
[zenoh]
router_listen = ["tcp/127.0.3.1:7447"]
[[rooms]]
id = "smart-room"
router_listen = ["tcp/127.0.1.1:7447"]
kqml = {{ enabled = false }}
{CARPET.replace("[[carpets]]", "[[rooms.carpets]]")}
{cart("walker").replace("[[objects]]", "[[rooms.objects]]")}
[[rooms]]
id = "hall"
router_listen = ["tcp/127.0.2.1:7447"]
kqml = {{ enabled = false }}
"""

READ = TagRead(reader="R1", time=1.0)


class Where:
    """An estimator whose poses lie in the room the test says."""

    def __init__(self, object_id: str, room: str) -> None:
        self.object_id = object_id
        self.room = room

    def __call__(self, _scan: Scan) -> Pose:
        return Pose(self.object_id, 0, 0.0, 100.0, 90.0, 0.0, 1.0, 1.0, ("R1",), "rigid", room=self.room)


def scan_of(object_id: str, seq: int, session: zenoh.Session) -> tuple[Scan, zenoh.Timestamp]:
    now, _hlc, timestamp = stamp(session)
    return Scan(object=object_id, seq=seq, time=now, reads=(READ,)), timestamp


def held(session: zenoh.Session, key: str) -> bool:
    return any(reply.ok is not None for reply in session.liveliness().get(key, timeout=2.0))


def test_a_pose_in_another_room_moves_the_agent_there_saying_so_in_both(
    zenoh_endpoint: str, caplog: pytest.LogCaptureFixture
) -> None:
    view = parse_building(BUILDING).room("smart-room")
    where = Where("walker", "smart-room")
    seen: list[tuple[str, object]] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        message = codec.decode(sample.payload.to_bytes(), AnyMessage)
        with lock:
            seen.append((str(sample.key_expr), message))

    with (
        zenoh.open(loopback_config("client", connect=[zenoh_endpoint])) as client,
        open_session(view, connect=[zenoh_endpoint]) as session,
        ObjectAgent(view, view.object("walker"), where, seq_base=5_000).start(session) as agent,
        caplog.at_level(logging.INFO, logger="roomsense.agents.object"),
    ):
        client.declare_subscriber("lab/*/objects/walker/*", on_sample)
        wait_for(lambda: held(client, "lab/smart-room/agents/object/walker"), what="the agent's token")
        first = agent.process(*scan_of("walker", 1, session))
        assert [type(m) for m in first] == [Pose, ObjectAppeared] and first[0].room == "smart-room"
        where.room = "hall"
        moved = agent.process(*scan_of("walker", 2, session))
        assert [type(m) for m in moved] == [ObjectLeaving, ObjectEntering, Pose]
        leaving, entering, pose = moved
        assert (leaving.to_room, entering.from_room, pose.room) == ("hall", "smart-room", "hall")
        assert [m.seq for m in first + moved] == [5_001, 5_002, 5_003, 5_004, 5_005]  # the numbers run on
        assert agent.room == "hall" and agent.keys.prefix == "lab/hall" and agent.handovers == 1
        wait_for(lambda: held(client, "lab/hall/agents/object/walker"), what="the token in hall")  # it travels
        assert not held(client, "lab/smart-room/agents/object/walker")
        replies = [r.ok for r in client.get("lab/*/objects/walker/state?kind=all", timeout=5.0) if r.ok is not None]
        assert [str(r.key_expr) for r in replies] == ["lab/hall/objects/walker/state"]
        state = json.loads(replies[0].payload.to_bytes())
        assert state["room"] == "hall" and state["seq_base"] == 5_000
        assert [m["seq"] for m in state["messages"]] == [5_001, 5_002, 5_003, 5_004, 5_005]  # both rooms
        wait_for(lambda: len(seen) >= 5, what="the five messages")
        with lock:
            keys = [(key, msgspec.structs.asdict(message)["seq"]) for key, message in seen]
    assert sorted(keys, key=lambda k: k[1]) == [
        ("lab/smart-room/objects/walker/pose", 5_001),
        ("lab/smart-room/objects/walker/events", 5_002),  # object-appeared
        ("lab/smart-room/objects/walker/events", 5_003),  # object-leaving
        ("lab/hall/objects/walker/events", 5_004),  # object-entering
        ("lab/hall/objects/walker/pose", 5_005),
    ]
    said = [r.getMessage() for r in caplog.records]
    told = "handed over from smart-room to hall"
    assert any(told in line and "no context agent in lab/smart-room" in line for line in said), said


def test_a_single_room_never_hands_over(zenoh_endpoint: str) -> None:
    deployment = parse_deployment(carpet_room() + cart("cart"))
    with (
        open_session(deployment, connect=[zenoh_endpoint]) as session,
        ObjectAgent(deployment, deployment.object("cart"), Where("cart", "test")).start(session) as agent,
    ):
        published = agent.process(*scan_of("cart", 1, session))
        published += agent.process(*scan_of("cart", 2, session))
    assert all(type(m) is not ObjectLeaving for m in published) and agent.handovers == 0 and agent.room == "test"
