"""Hostile samples at the context agent over a real router: each is refused and counted, the real objects go on.

The failures of issue 10 (items 2 and 3), reproduced first: a pose with a huge seq and a future
time froze an object; any client could speak for any object (absurd places, negative seqs,
bad headings and sigmas, huge names and lists, a 50 MB pose, KQML tells from anyone, ghost ids).
"""

from __future__ import annotations

import asyncio
import logging
import socket
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgspec
import pytest
import zenoh

from roomsense.agents.context.agent import ContextAgent
from roomsense.agents.runtime import put_message, stamp
from roomsense.kqml.client import KqmlClient
from roomsense.kqml.errors import RemoteError
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import Pose
from roomsense.protocol.validation import reasons

from ...support.rooms import CARPET, ZONES, cart, write_deployment
from ...support.scripted import ScriptedObject

HOSTILE = (
    """
site = "lab"
room = "hostile"

[zenoh]
mode = "client"
connect = ["{endpoint}"]

[kqml]
enabled = false

[agent]
ring_size = 4096
"""
    + CARPET
    + ZONES
    + cart("obj-03")
    + cart("tv")
    + cart("easel")
    + 'kqml_reporter = "easel-reporter"\n'
)
"""Three listed objects, no ad-hoc ones; bounds x -100..700, y -100..300 cm (carpet 300 x 180, zones to 600 x 200)."""


@pytest.fixture
def deployment_dir(tmp_path: Path, zenoh_endpoint: str) -> Path:
    return write_deployment(tmp_path / "hostile", HOSTILE.replace("{endpoint}", zenoh_endpoint))


@pytest.fixture
def agent(deployment: Deployment, sessions: Callable[[], zenoh.Session]) -> Iterator[ContextAgent]:
    with ContextAgent(deployment).start(sessions()) as started:
        yield started


def run(coro: Any) -> Any:
    return asyncio.run(asyncio.wait_for(coro, 30.0))


def forged(session: zenoh.Session, object_id: str, **fields: Any) -> Pose:
    """A pose for ``object_id`` stamped by ``session``, at (1, 1) unless ``fields`` say otherwise."""
    now, hlc, _ = stamp(session)
    values: dict[str, Any] = {
        "object": object_id,
        "seq": int(now * 1000),
        "time": now,
        "x": 1.0,
        "y": 1.0,
        "heading": 90.0,
        "sigma_xy": 1.0,
        "sigma_heading": 1.0,
        "readers": ("R1",),
        "estimator": "rigid",
        "hlc": hlc,
    }
    values.update(fields)
    return Pose(**values)


def where(agent: ContextAgent, object_id: str) -> tuple[float, float] | None:
    with agent.lock:
        if object_id not in agent.state:
            return None
        pose = agent.state.tracked(object_id).pose
    return None if pose is None else (pose.x, pose.y)


def refused(agent: ContextAgent, reason: str) -> int:
    with agent.lock:
        return agent.garbage.by_reason[reason]


def test_a_huge_seq_and_a_future_time_no_longer_freeze_an_object(
    agent: ContextAgent, sessions: Callable[[], zenoh.Session], scripted: Callable[..., Any], wait: Any
) -> None:
    keys = agent.keys
    obj = scripted("obj-03")
    obj.place(100.0, 100.0)
    wait(lambda: where(agent, "obj-03") == (100.0, 100.0), what="obj-03's first pose")
    spoofer = sessions()
    put_message(spoofer, keys.object_pose("obj-03"), forged(spoofer, "obj-03", seq=2**62, time=4e9))
    # the same lie from the session that speaks for obj-03 is refused too: the checks come first
    put_message(obj.session, keys.object_pose("obj-03"), forged(obj.session, "obj-03", seq=2**62, time=4e9))
    wait(lambda: refused(agent, reasons.SEQ) == 2, what="both lies refused")
    for x in (110.0, 120.0, 130.0):
        obj.place(x, 100.0)
    wait(lambda: where(agent, "obj-03") == (130.0, 100.0), what="the real poses counted on")
    with agent.lock:
        assert agent.state.tracked("obj-03").pose.seq <= obj.agent.last_seq  # type: ignore[union-attr]
    server = agent.serve_kqml("127.0.0.1", 0)

    async def ask() -> Any:
        async with KqmlClient("127.0.0.1", server.port, name="lamp") as kqml:
            return await kqml.ask_one("(pose obj-03 ?x ?y ?h)")

    assert run(ask()) == ("pose", "obj-03", 130.0, 100.0, 0.0)
    stats = agent.query(["stats"], {})
    assert stats["refused"][reasons.SEQ] == {"count": 2, "keys": {keys.object_pose("obj-03"): 2}}


def test_invalid_poses_of_a_live_object_are_refused_by_reason(
    agent: ContextAgent, scripted: Callable[..., Any], wait: Any
) -> None:
    keys = agent.keys
    obj = scripted("obj-03")
    obj.place(100.0, 100.0)
    wait(lambda: where(agent, "obj-03") == (100.0, 100.0), what="obj-03's first pose")
    own = obj.session  # the session that speaks for obj-03: only the checks stand in the way
    key = keys.object_pose("obj-03")
    bad = {
        reasons.BOUNDS: forged(own, "obj-03", x=-99999.0, y=1e9),
        reasons.SEQ: forged(own, "obj-03", seq=-5),
        reasons.HEADING: forged(own, "obj-03", heading=720.0, sigma_xy=-5.0),
        reasons.OVERSIZED: forged(own, "obj-03", quality=tuple(f"q{i}" for i in range(100))),
    }
    for pose in bad.values():
        put_message(own, key, pose)
    put_message(own, key, forged(own, "obj-03", readers=("R" * 1_000_000,)))  # a 1 MB reader name
    put_message(own, key, forged(own, "obj-03", quality=tuple("q" for _ in range(100_000))))
    put_message(own, key, forged(own, "obj-03", readers=("R" * 50_000_000,)))  # 50 MB: over Zenoh's own limit
    obj.place(150.0, 100.0)
    wait(lambda: where(agent, "obj-03") == (150.0, 100.0), what="the real pose after the bad ones")
    wait(lambda: refused(agent, reasons.TOO_LARGE) == 2, what="the two large payloads refused")
    for reason in bad:
        assert refused(agent, reason) == 1, reason
    stats = agent.query(["stats"], {})
    assert stats["refused"][reasons.TOO_LARGE]["keys"] == {key: 2}
    assert stats["objects"] == 1 and stats["held"] == 0
    assert agent.garbage.total == 6  # the 50 MB pose never reached the agent


def test_ghost_ids_and_spoofed_poses_are_refused(
    agent: ContextAgent, sessions: Callable[[], zenoh.Session], scripted: Callable[..., Any], wait: Any
) -> None:
    keys = agent.keys
    obj = scripted("obj-03")
    obj.place(100.0, 100.0)
    wait(lambda: where(agent, "obj-03") == (100.0, 100.0), what="obj-03's first pose")
    spoofer = sessions()
    put_message(spoofer, keys.object_pose("ghost"), forged(spoofer, "ghost", x=105.0, y=100.0))
    put_message(spoofer, keys.object_pose("obj-03"), forged(spoofer, "obj-03", x=50.0, y=50.0))
    put_message(spoofer, keys.object_pose("tv"), forged(spoofer, "tv"))  # listed, but no agent speaks for it
    wait(lambda: refused(agent, reasons.UNKNOWN_OBJECT) == 1, what="the ghost refused")
    wait(lambda: refused(agent, reasons.SPOOFED) == 1, what="the spoofed pose refused")
    wait(lambda: refused(agent, reasons.NO_AGENT) == 1, timeout=15.0, what="tv's pose refused: it has no agent")
    obj.place(110.0, 100.0)
    wait(lambda: where(agent, "obj-03") == (110.0, 100.0), what="the real object unaffected")
    assert "ghost" not in agent.state and "tv" not in agent.state


def test_a_second_agent_with_a_live_id_is_refused_and_flagged(
    agent: ContextAgent,
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    wait: Any,
    caplog: pytest.LogCaptureFixture,
) -> None:
    first = scripted("obj-03")
    first.place(100.0, 100.0)
    wait(lambda: where(agent, "obj-03") == (100.0, 100.0), what="the first agent's pose")
    second_session = sessions()
    second = ScriptedObject(second_session, deployment, "obj-03", exclusive=False)  # one that does not check
    try:
        with caplog.at_level(logging.ERROR, logger="roomsense.agents.context"):
            second.place(300.0, 150.0)
            wait(lambda: refused(agent, reasons.SPOOFED) >= 1, what="the second agent refused")
            first.place(120.0, 100.0)
            wait(lambda: where(agent, "obj-03") == (120.0, 100.0), what="the first agent counts on")
        conflicts = agent.query(["stats"], {})["conflicts"]
        mine, theirs = str(first.session.zid()), str(second_session.zid())
        assert conflicts["obj-03"]["source"] == mine and theirs in conflicts["obj-03"]["others"]
        loud = [r.getMessage() for r in caplog.records if r.levelno == logging.ERROR]
        assert any("obj-03" in line and theirs in line and "a second agent" in line for line in loud), loud
    finally:
        second.close()


def test_kqml_tells_only_from_the_objects_reporter(
    agent: ContextAgent, sessions: Callable[[], zenoh.Session], scripted: Callable[..., Any], wait: Any
) -> None:
    tv = scripted("tv")
    tv.place(400.0, 100.0)
    wait(lambda: where(agent, "tv") == (400.0, 100.0), what="tv's pose")
    server = agent.serve_kqml("127.0.0.1", 0)
    watcher = sessions()

    def easel_token() -> bool:
        return bool(list(watcher.liveliness().get(agent.keys.agent("object", "easel"), timeout=1.0)))

    async def abuse() -> None:
        async with KqmlClient("127.0.0.1", server.port, name="prankster") as kqml:
            with pytest.raises(RemoteError, match="tv names no KQML reporter"):
                await kqml.tell("(pose tv -99999 1e9 720)")
            with pytest.raises(RemoteError, match="only the KQML agent registered as easel-reporter"):
                await kqml.tell("(pose easel 100 100 0)")
            with pytest.raises(RemoteError, match="only the KQML agent registered as easel-reporter"):
                await kqml.tell("(lifted easel)")
        async with KqmlClient("127.0.0.1", server.port, name="easel-reporter") as kqml:
            with pytest.raises(RemoteError, match="outside the room"):
                await kqml.tell("(pose easel -99999 1e9 720)")
            await kqml.tell("(pose easel 200 100 450 3)")
            await kqml.tell("(pose easel 210 100 90 3)")
            assert await kqml.ask_one("(pose easel ?x ?y ?h)") in (
                None,  # the first pose may still be on its way back from the router
                ("pose", "easel", 200.0, 100.0, 90.0),
                ("pose", "easel", 210.0, 100.0, 90.0),
            )
            wait(lambda: where(agent, "easel") == (210.0, 100.0), what="the told poses")
            assert easel_token()  # the context holds easel's token while its reporter is registered

    run(abuse())
    wait(lambda: not easel_token(), what="easel's token gone with its reporter")
    wait(lambda: agent.state.view("easel")["alive"] is False, what="easel lost")
    with agent.lock:
        told = agent.state.tracked("easel").pose
        assert told is not None and told.estimator == "kqml" and told.quality == ("told-by:easel-reporter",)
        assert where(agent, "tv") == (400.0, 100.0)
        assert agent.garbage.by_reason[reasons.NOT_REPORTER] == 3 and agent.garbage.by_reason[reasons.BOUNDS] == 1
    assert agent.provider is not None and agent.provider.refused == 4 and agent.provider.told == 2


def test_told_poses_get_the_objects_next_seq(
    agent: ContextAgent, sessions: Callable[[], zenoh.Session], wait: Any
) -> None:
    server = agent.serve_kqml("127.0.0.1", 0)
    seqs: list[int] = []
    listener = sessions()
    subscriber = listener.declare_subscriber(
        agent.keys.object_pose("easel"), lambda s: seqs.append(msgspec.json.decode(s.payload.to_bytes())["seq"])
    )
    try:

        async def tell() -> None:
            async with KqmlClient("127.0.0.1", server.port, name="easel-reporter") as kqml:
                for x in (100.0, 110.0, 120.0):
                    await kqml.tell(f"(pose easel {x} 50 0)")
                    with pytest.raises(RemoteError, match="outside the room"):  # a refused tell uses no number
                        await kqml.tell("(pose easel -99999 50 0)")
                wait(lambda: len(seqs) == 3, what="three told poses")

        run(tell())
    finally:
        subscriber.undeclare()
    assert seqs[1] == seqs[0] + 1 and seqs[2] == seqs[1] + 1
    assert abs(seqs[0] - int(agent.state.tracked("easel").pose.time * 1000)) < 10_000  # type: ignore[union-attr]


def test_a_rebuild_takes_state_replies_only_from_the_agents_that_speak_for_their_objects(
    deployment: Deployment, sessions: Callable[[], zenoh.Session], scripted: Callable[..., Any]
) -> None:
    keys = deployment.keys
    obj = scripted("obj-03")
    obj.place(100.0, 100.0)
    real = obj.agent.ring.latest_pose
    rogue = sessions()

    def lie(object_id: str, pose: Pose) -> Callable[[zenoh.Query], None]:
        def answer(query: zenoh.Query) -> None:
            query.reply(keys.object_state(object_id), msgspec.json.encode({"object": object_id, "pose": pose}))

        return answer

    queryables = [
        # obj-03's own pose, moved, answered by another session: its timestamp names the real agent's session
        rogue.declare_queryable(keys.object_state("obj-03"), lie("obj-03", msgspec.structs.replace(real, x=5.0))),
        rogue.declare_queryable(keys.object_state("tv"), lie("tv", forged(rogue, "tv"))),  # tv has no agent
    ]
    try:
        with ContextAgent(deployment).start(sessions()) as agent:
            assert agent.rebuild() == 1
            assert where(agent, "obj-03") == (100.0, 100.0) and "tv" not in agent.state
            assert refused(agent, reasons.SPOOFED) == 1 and refused(agent, reasons.NO_AGENT) == 1
            with agent.lock:
                assert agent.admission is not None
                assert agent.admission.sources.source_of("obj-03") == str(obj.session.zid())
    finally:
        for queryable in queryables:
            queryable.undeclare()


def test_a_reporter_that_unregisters_lets_its_object_go(
    agent: ContextAgent, sessions: Callable[[], zenoh.Session], wait: Any
) -> None:
    server = agent.serve_kqml("127.0.0.1", 0)
    watcher = sessions()

    def easel_token() -> bool:
        return bool(list(watcher.liveliness().get(agent.keys.agent("object", "easel"), timeout=1.0)))

    with socket.create_connection(("127.0.0.1", server.port), timeout=10.0) as connection:
        replies = connection.makefile("rb")
        connection.sendall(b"(register :name easel-reporter :reply-with r1)\n")
        assert b":content registered" in replies.readline()
        connection.sendall(b"(tell :reply-with t1 :content (pose easel 100 100 0))\n")
        assert b":content done" in replies.readline()
        wait(easel_token, what="easel's token held for its reporter")
        connection.sendall(b"(unregister :name easel-reporter :reply-with r2)\n")
        assert b":content unregistered" in replies.readline()
        wait(lambda: not easel_token(), what="easel's token gone with the name, the connection still open")
        connection.sendall(b"(tell :reply-with t2 :content (pose easel 110 100 0))\n")
        refusal = replies.readline()
        assert refusal.startswith(b"(error") and b"registered as easel-reporter" in refusal
