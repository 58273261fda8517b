"""The object agent over simulated readers, against a real in-process Zenoh router."""

from __future__ import annotations

import itertools
import json
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import pytest
import zenoh

from roomsense.agents.runtime import decode_sample, open_session
from roomsense.protocol.deployment import Deployment, parse_deployment
from roomsense.protocol.messages import (
    ObjectAppeared,
    ObjectEvent,
    ObjectLifted,
    ObjectMoved,
    ObjectPlaced,
    Pose,
)

from ...support.rooms import cart_room
from ...support.waiting import eventually

AGENT = {"scan_hz": 20.0, "placed_after_s": 0.3, "lifted_after_scans": 3, "ring_size": 64}


def deployment_with(motion: str) -> Deployment:
    return parse_deployment(cart_room(motion, **AGENT))


@dataclass
class Collector:
    """Everything published under the object's keys, decoded, in arrival order."""

    poses: list[Pose] = field(default_factory=list)
    events: list[object] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_pose(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.poses.append(decode_sample(sample, Pose))

    def on_event(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.events.append(decode_sample(sample, ObjectEvent))

    def kinds(self) -> list[type]:
        with self.lock:
            return [type(event) for event in self.events]

    def all_by_arrival(self) -> list[object]:
        with self.lock:
            return sorted([*self.poses, *self.events], key=lambda message: message.seq)


@pytest.fixture
def watcher(zenoh_endpoint: str) -> Iterator[tuple[zenoh.Session, Collector]]:
    collector = Collector()
    with open_session(connect=[zenoh_endpoint]) as session:
        subscribers = [
            session.declare_subscriber("lab/test/objects/cart/pose", collector.on_pose),
            session.declare_subscriber("lab/test/objects/cart/events", collector.on_event),
        ]
        yield session, collector
        for subscriber in subscribers:
            subscriber.undeclare()


def test_appeared_moved_placed_in_order_with_increasing_seq(watcher, run_object) -> None:
    _session, collector = watcher
    motion = (
        "{ waypoints = [[100.0, 90.0, 0.0], [160.0, 90.0, 0.0]], speed_cm_s = 60.0, dwell_s = 0.8, "
        "miss = 0.0, neighbour = 0.0 }"
    )
    time.sleep(0.2)
    run_object(deployment_with(motion))
    assert eventually(lambda: collector.kinds().count(ObjectPlaced) >= 2, timeout=15)
    kinds = collector.kinds()
    assert kinds[0] is ObjectAppeared
    first_move = kinds.index(ObjectMoved)
    assert ObjectPlaced in kinds[:first_move], "the first stop settles before the move"
    assert ObjectPlaced in kinds[first_move:], "the object settles again after moving"
    messages = collector.all_by_arrival()
    seqs = [message.seq for message in messages]
    assert seqs == sorted(set(seqs)), "one counter for poses and events, no duplicates"
    assert seqs[-1] - seqs[0] + 1 == len(seqs), "no gaps: every pose and event arrived"
    with collector.lock:
        first_pose = collector.poses[0]
        appeared = collector.events[0]
    assert first_pose.seq < appeared.seq and appeared.pose.x == first_pose.x
    assert abs(first_pose.x - 100.0) < 6 and abs(first_pose.y - 90.0) < 6
    assert first_pose.readers == ("R1", "R2", "R3", "R4") and first_pose.hlc
    moves = [event for event in collector.events if isinstance(event, ObjectMoved)]
    assert all(event.distance > 2.0 or event.turn > 3.0 for event in moves)


def test_lifted_when_reads_stop_and_appeared_when_back(watcher, run_object) -> None:
    _session, collector = watcher
    # Off the carpet (x < -60) nothing is read: the stand is "lifted"; back on it, it appears again.
    motion = (
        "{ waypoints = [[100.0, 90.0, 0.0], [-150.0, 90.0, 0.0]], speed_cm_s = 1000.0, dwell_s = 0.6, "
        "miss = 0.0, neighbour = 0.0 }"
    )
    time.sleep(0.2)
    run_object(deployment_with(motion))
    assert eventually(lambda: collector.kinds().count(ObjectAppeared) >= 2, timeout=15)
    kinds = collector.kinds()
    lifted_at = kinds.index(ObjectLifted)
    assert kinds.index(ObjectAppeared) < lifted_at < len(kinds) - 1 - kinds[::-1].index(ObjectAppeared)
    with collector.lock:
        lifted = next(event for event in collector.events if isinstance(event, ObjectLifted))
    assert lifted.last is not None


def test_state_queryable_answers_latest_pose_and_since(watcher, run_object) -> None:
    session, collector = watcher
    time.sleep(0.2)
    run_object(deployment_with('{ route = "static", waypoints = [[120.0, 90.0, 45.0]], miss = 0.0 }'))
    assert eventually(lambda: ObjectPlaced in collector.kinds())
    # a still object repeats its pose only as a keep-alive: wait for one after the first
    assert eventually(lambda: len(collector.poses) >= 2)

    def ask(selector: str) -> list[zenoh.Reply]:
        return list(session.get(selector, timeout=5))

    [reply] = ask("lab/test/objects/cart/state")
    body = json.loads(reply.ok.payload.to_bytes())
    assert str(reply.ok.key_expr) == "lab/test/objects/cart/state"
    assert body["object"] == "cart" and body["pose"]["type"] == "pose"
    assert [m["type"] for m in body["messages"]][:2] == ["object-appeared", "object-placed"]
    first = body["oldest"]
    [reply] = ask(f"lab/test/objects/cart/state?since={first}")
    since = json.loads(reply.ok.payload.to_bytes())
    assert since["complete"] is True
    assert all(m["seq"] > first for m in since["messages"])
    assert {m["type"] for m in since["messages"]} >= {"pose", "object-placed"}
    [reply] = ask("lab/test/objects/cart/state?since=soon")
    assert reply.err is not None
    assert "since='soon'" in json.loads(reply.err.payload.to_bytes())["error"]
    [reply] = ask("lab/test/objects/cart/state?since=0")
    assert json.loads(reply.ok.payload.to_bytes())["complete"] is False, "seq numbers start far above 0"


def test_keepalive_publishes_a_still_pose_at_a_low_rate(watcher, run_object) -> None:
    _session, collector = watcher
    time.sleep(0.2)
    run_object(
        deployment_with('{ route = "static", waypoints = [[120.0, 90.0, 0.0]], miss = 0.0, neighbour = 0.0 }'),
        keepalive_s=0.25,
    )
    assert eventually(lambda: len(collector.poses) >= 4, timeout=10)
    with collector.lock:
        poses = list(collector.poses)
    # 20 scans per second, but an unchanged pose is only repeated as a keep-alive (every 0.25 s)
    repeats = [(a, b) for a, b in itertools.pairwise(poses) if (a.x, a.y, a.heading) == (b.x, b.y, b.heading)]
    assert repeats, "the still pose is repeated"
    assert all(b.time - a.time >= 0.2 for a, b in repeats)
