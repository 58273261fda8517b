"""One id, one agent, loudly: two live agents with one object id are found, and one of them stops saying why.

The exclusive start cannot see a second agent that starts at the same moment, nor one started against
another router not linked to the room's yet; the agents' watch (``agents/object/twins.py``) does.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

import pytest
import zenoh

from roomsense.agents.context.agent import ContextAgent
from roomsense.agents.object.agent import ObjectAgent
from roomsense.agents.object.errors import ObjectAgentError
from roomsense.agents.runtime import open_session
from roomsense.protocol.building import parse_building
from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.messages import Pose, Scan

from ...support.network import free_port, loopback_config
from ...support.processes import kill_if_running, start_object_agent
from ...support.rooms import cart_room, write_deployment
from ...support.waiting import wait_for
from .test_handover_steps import BUILDING

STILL = '{ route = "static", waypoints = [[120.0, 90.0, 0.0]], miss = 0.0, neighbour = 0.0 }'


class Twin(ObjectAgent):
    """An agent that skips the exclusive start, as two agents started at the same moment both do."""

    exclusive = False


def still(_scan: Scan) -> Pose:
    return Pose("cart", 0, 0.0, 120.0, 90.0, 0.0, 1.0, 1.0, ("R1",), "rigid")


def test_two_agents_started_at_once_one_stops_and_both_say_so(
    zenoh_endpoint: str, caplog: pytest.LogCaptureFixture
) -> None:
    deployment = parse_deployment(cart_room(STILL))
    older = Twin(deployment, deployment.object("cart"), still, seq_base=1_000, twin_check_s=0.2)
    younger = Twin(deployment, deployment.object("cart"), still, seq_base=2_000, twin_check_s=0.2)
    stop = threading.Event()
    failures: dict[str, BaseException] = {}

    def run(name: str, agent: ObjectAgent) -> None:
        try:
            agent.run(stop)
        except ObjectAgentError as exc:
            failures[name] = exc

    with (
        zenoh.open(loopback_config("client", connect=[zenoh_endpoint])) as one,
        zenoh.open(loopback_config("client", connect=[zenoh_endpoint])) as two,
        caplog.at_level(logging.ERROR, logger="roomsense.agents.object"),
    ):
        older.start(one)
        younger.start(two)
        pair = (("older", older), ("younger", younger))
        threads = [threading.Thread(target=run, args=item, daemon=True) for item in pair]
        for thread in threads:
            thread.start()
        try:
            wait_for(lambda: "younger" in failures, what="the younger agent to stop")
            assert "older" not in failures
        finally:
            stop.set()
            for thread in threads:
                thread.join(10)
            younger.close()
            older.close()
    said = str(failures["younger"])
    assert f"object cart is live already in lab/test: another agent (zenoh {one.zid()}, numbering from 1000)" in said
    assert "started first; this one stops. Stop that one first, or give this one another id" in said
    loud = [r.getMessage() for r in caplog.records if r.levelno == logging.ERROR]
    assert any(f"a second agent with the id 'cart' is live in lab/test (zenoh {two.zid()}" in line for line in loud)
    assert any("is live already" in line for line in loud), loud


def test_an_agent_started_on_an_unlinked_router_stops_once_the_routers_meet(tmp_path: Path) -> None:
    """``--connect`` to another router: neither agent saw the other; once the routers link, the room's choice stays."""
    room_router, other_router = (f"tcp/127.0.{n}.1:{free_port()}" for n in (1, 2))
    folder = write_deployment(tmp_path / "room", cart_room(STILL))
    deployment = parse_deployment(cart_room(STILL))
    first_log, second_log = tmp_path / "first.log", tmp_path / "second.log"
    with (
        zenoh.open(loopback_config("router", listen=[room_router])),
        zenoh.open(loopback_config("router", listen=[other_router])),
        open_session(deployment, connect=[room_router]) as context_session,
        ContextAgent(deployment).start(context_session) as context,
    ):
        first = start_object_agent(folder, "cart", first_log, "--connect", room_router)
        second = start_object_agent(folder, "cart", second_log, "--connect", other_router)
        try:
            wait_for(lambda: context.query(["objects"], {}), timeout=30, what="the first agent's pose in the room")
            wait_for(lambda: "object agent cart on lab/test" in second_log.read_text(), timeout=30, what="second")
            assert context.query(["stats"], {})["conflicts"] == {}  # the room has heard only the first one
            with zenoh.open(loopback_config("router", connect=[room_router, other_router])):  # the routers meet
                assert second.wait(60) != 0
                wait_for(lambda: "a second agent with the id 'cart' is live in lab/test" in first_log.read_text())
                assert "answers for it and the context of lab/test takes" in second_log.read_text()
                assert first.poll() is None  # the room's agent goes on
                conflicts = context.query(["stats"], {})["conflicts"]
                source = context.query(["sources", "cart"], {})["source"]
        finally:
            kill_if_running(second)
            kill_if_running(first)
    said = second_log.read_text()
    second_zid = said.split("zenoh ", 1)[1].split()[0]  # from its first line: "…; zenoh <id> via …"
    assert "roomsense: error: object cart is live already in lab/test: another agent (zenoh" in said
    assert "answers for it and the context of lab/test takes" in said
    assert "this one stops. Stop that one first, or give this one another id" in said
    told = first_log.read_text()
    assert f"a second agent with the id 'cart' is live in lab/test (zenoh {second_zid}" in told
    first_zid = told.split("zenoh ", 1)[1].split()[0]
    assert source == first_zid  # the room still takes the first agent's samples
    assert list(conflicts) in ([], ["cart"])  # the second one's samples, if any reached the room, were refused


def test_in_a_building_an_agent_with_the_id_of_an_object_in_another_room_stops_too(zenoh_endpoint: str) -> None:
    building = parse_building(BUILDING)
    smart_room, hall = building.room("smart-room"), building.room("hall")
    walker = smart_room.object("walker")
    older = Twin(smart_room, walker, still, seq_base=1_000, twin_check_s=0.2)
    younger = Twin(hall, walker, still, seq_base=2_000, twin_check_s=0.2)
    stop = threading.Event()
    failures: list[BaseException] = []

    def run(agent: ObjectAgent) -> None:
        try:
            agent.run(stop)
        except ObjectAgentError as exc:
            failures.append(exc)

    with (
        zenoh.open(loopback_config("client", connect=[zenoh_endpoint])) as one,
        zenoh.open(loopback_config("client", connect=[zenoh_endpoint])) as two,
        older.start(one),
        younger.start(two),
    ):
        threads = [threading.Thread(target=run, args=(agent,), daemon=True) for agent in (older, younger)]
        for thread in threads:
            thread.start()
        try:
            wait_for(lambda: failures, what="one of the two to stop")
        finally:
            stop.set()
            for thread in threads:
                thread.join(10)
    assert len(failures) == 1
    said = str(failures[0])
    assert "object walker is live already in lab/hall: another agent (zenoh" in said
    assert f"{one.zid()} started first (the other speaks in lab/smart-room); this one stops" in said
