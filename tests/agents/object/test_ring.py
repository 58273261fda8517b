"""The ring's horizon: its size per object, what it holds, and how long an outage of the store it covers."""

from __future__ import annotations

import json

import msgspec
import pytest
import zenoh

from roomsense.agents.object.agent import ObjectAgent
from roomsense.agents.object.ring import RATE_WINDOW_S, StateRing
from roomsense.agents.runtime import stamp
from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.messages import Pose, ReaderDown, Scan, TagRead

from ...support.network import loopback_config
from ...support.rooms import carpet_room, cart


def pose(seq: int, t: float) -> Pose:
    return Pose(
        object="o",
        seq=seq,
        time=t,
        x=1.0,
        y=2.0,
        heading=None,
        sigma_xy=1.0,
        sigma_heading=None,
        readers=("R1",),
        estimator="rigid",
    )


def test_the_snapshot_says_what_the_ring_holds_and_its_horizon() -> None:
    ring = StateRing(100)
    empty = ring.snapshot(now=1000.0)
    assert (empty["ring_size"], empty["held"], empty["oldest"], empty["newest"]) == (100, 0, None, None)
    assert empty["rate_hz"] == 0.0 and empty["horizon_s"] is None
    for i in range(50):  # 10 messages a second for 5 s
        ring.append(pose(1000 + i, 995.0 + 0.1 * i))
    snapshot = ring.snapshot(now=1000.0)
    assert (snapshot["held"], snapshot["oldest"], snapshot["newest"]) == (50, 1000, 1049)
    assert snapshot["oldest_time"] == 995.0 and snapshot["newest_time"] == pytest.approx(999.9)
    assert snapshot["rate_hz"] == pytest.approx(10.0) and snapshot["horizon_s"] == pytest.approx(10.0)
    for i in range(50, 250):  # full, and still 10 a second: 100 messages are 10 s
        ring.append(pose(1000 + i, 995.0 + 0.1 * i))
    snapshot = ring.snapshot(now=1020.0)
    assert (snapshot["held"], snapshot["oldest"], snapshot["newest"]) == (100, 1150, 1249)
    assert snapshot["rate_hz"] == pytest.approx(10.0, rel=0.02) and snapshot["horizon_s"] == pytest.approx(
        10.0, rel=0.02
    )
    later = ring.snapshot(now=1020.0 + RATE_WINDOW_S + 1.0)  # nothing published lately: nothing is pushed out
    assert later["rate_hz"] == 0.0 and later["horizon_s"] is None and later["held"] == 100


def test_a_slower_object_has_a_longer_horizon() -> None:
    ring = StateRing(1024)
    for i in range(30):  # a still object: its keep-alive pose once a second
        ring.append(pose(i + 1, 970.0 + i))
    ring.append(ReaderDown(object="o", seq=31, time=999.5, reader="R1"))
    snapshot = ring.snapshot(now=1000.0)
    assert snapshot["rate_hz"] == pytest.approx(1.1) and snapshot["horizon_s"] == pytest.approx(1024 / 1.1, abs=0.1)
    assert ring.first_seq == 1


ROOM = carpet_room(ring_size=64) + cart("wide") + cart("narrow") + "ring_size = 8\n"


def test_an_object_of_its_own_ring_size_and_its_state_reply(zenoh_endpoint: str, zenoh_client: zenoh.Session) -> None:
    deployment = parse_deployment(ROOM)
    assert deployment.object("narrow").ring_size == 8 and deployment.object("wide").ring_size == 0
    session = zenoh.open(loopback_config("client", connect=[zenoh_endpoint]))
    try:
        agents = {
            object_id: ObjectAgent(deployment, deployment.object(object_id), _estimate, seq_base=7_000).start(session)
            for object_id in ("wide", "narrow")
        }
        assert agents["wide"].ring.size == 64 and agents["narrow"].ring.size == 8  # [[objects]] ring_size, else [agent]
        for agent in agents.values():
            before = _state(zenoh_client, agent)
            assert before["seq_base"] == 7_000 and before["held"] == 0 and before["horizon_s"] is None
            for _ in range(12):
                now, _, timestamp = stamp(session)
                agent.process(
                    Scan(object=agent.object_id, seq=agent.next_scan_seq(), time=now, reads=(TagRead("R1", now),)),
                    timestamp,
                )
        wide, narrow = _state(zenoh_client, agents["wide"]), _state(zenoh_client, agents["narrow"])
        assert wide["ring_size"] == 64 and narrow["ring_size"] == 8
        assert narrow["held"] == 8 and narrow["newest"] == agents["narrow"].last_seq
        assert narrow["oldest"] == agents["narrow"].last_seq - 7 and narrow["seq_base"] == 7_000
        assert wide["oldest"] == 7_001 and wide["seq_base"] == 7_000
        assert narrow["rate_hz"] > 0 and narrow["horizon_s"] == pytest.approx(8 / narrow["rate_hz"], rel=0.01)
        for agent in agents.values():
            agent.close()
    finally:
        session.close()


def _state(client: zenoh.Session, agent: ObjectAgent) -> dict[str, object]:
    replies = [r for r in client.get(agent.keys.object_state(agent.object_id), timeout=5.0) if r.ok is not None]
    assert len(replies) == 1
    body: dict[str, object] = json.loads(replies[0].ok.payload.to_bytes())
    return body


def _estimate(scan: Scan) -> Pose:
    return msgspec.structs.replace(pose(0, scan.time), x=float(scan.seq))  # a centimetre a scan: each is published
