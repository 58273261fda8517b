"""The context agent over a real Zenoh router: ingest, derived events, queries from a plain client, garbage."""

from __future__ import annotations

import json
from collections.abc import Callable
from functools import partial
from typing import Any

import zenoh

from roomsense.agents.context.agent import ContextAgent
from roomsense.agents.runtime import put_message, reply_json, stamp
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import ContextEvent, Occupancy, PlayerEntered, TileOccupancy, ZoneEntered, ZoneLeft

from ...support import replies

get_json = partial(replies.get_json, check_encoding=True)


def test_plain_client_queries_the_context(
    deployment: Deployment, sessions: Callable[[], zenoh.Session], scripted: Callable[..., Any], wait: Any
) -> None:
    client = sessions()
    prefix = deployment.keys.prefix
    with ContextAgent(deployment).start(sessions()) as agent:
        a, b, c = scripted("a"), scripted("b"), scripted("c")
        a.place(100.0, 100.0, heading=0.0)
        b.place(150.0, 100.0, heading=180.0)
        c.place(500.0, 100.0, heading=None)
        wait(
            lambda: [o["alive"] for o in get_json(client, f"{prefix}/context/objects")] == [True, True, True],
            what="three live objects",
        )

        objects = {o["id"]: o for o in get_json(client, f"{prefix}/context/objects")}
        assert objects["a"]["pose"]["x"] == 100.0 and objects["a"]["zones"] == ["stage"]
        assert objects["a"]["near"] == ["b"] and objects["a"]["alive"] is True
        assert objects["c"]["pose"]["heading"] is None and objects["c"]["zones"] == ["audience"]
        one = get_json(client, f"{prefix}/context/objects/b")
        assert one["id"] == "b" and one["uncertainty_cm"] == 4.0 and one["age_s"] >= 0
        assert get_json(client, f"{prefix}/context/zones/stage") == {"zone": "stage", "objects": ["a", "b"]}
        assert get_json(client, f"{prefix}/context/zones") == {"audience": ["c"], "stage": ["a", "b"]}
        nearest = get_json(client, f"{prefix}/context/nearest?x=480;y=100;k=2")
        assert [n["object"] for n in nearest] == ["c", "b"] and nearest[0]["distance"] == 20.0
        assert [n["object"] for n in get_json(client, f"{prefix}/context/nearest?object=a;k=1")] == ["b"]
        assert get_json(client, f"{prefix}/context/near") == [{"a": "a", "b": "b", "distance": 50.0}]
        a_faces_b = {"object": "a", "target": "b", "kind": "object"}
        b_faces_a = {"object": "b", "target": "a", "kind": "object"}
        # facing is evaluated on the agent's facing tick: wait until it has seen both poses
        wait(lambda: len(get_json(client, f"{prefix}/context/facing")) >= 2, what="two facing pairs")
        facing = get_json(client, f"{prefix}/context/facing")
        assert a_faces_b in facing
        assert b_faces_a in facing

        error = get_json(client, f"{prefix}/context/nearest?x=abc;k=2")["error-reply"]
        assert "x='abc' is not a number" in error["error"]
        assert "unknown object 'zz'" in get_json(client, f"{prefix}/context/objects/zz")["error-reply"]["error"]
        assert "unknown context key" in get_json(client, f"{prefix}/context/bogus")["error-reply"]["error"]
        assert agent.garbage.total == 0


def test_a_wildcard_get_answers_one_reply_per_key_as_a_storage_does(
    deployment: Deployment, sessions: Callable[[], zenoh.Session], scripted: Callable[..., Any], wait: Any
) -> None:
    client = sessions()
    prefix = deployment.keys.prefix
    with ContextAgent(deployment).start(sessions()):
        a, b = scripted("a"), scripted("b")
        a.place(100.0, 100.0, heading=0.0)
        b.place(150.0, 100.0, heading=180.0)
        wait(lambda: len(get_json(client, f"{prefix}/context/objects")) == 2, what="two objects")

        def every(key: str) -> dict[str, Any]:
            found = client.get(key, timeout=5.0, consolidation=zenoh.ConsolidationMode.NONE)
            answers = [reply.ok for reply in found]
            assert all(sample is not None for sample in answers), key
            head = f"{prefix}/context/"
            return {str(s.key_expr).removeprefix(head): json.loads(s.payload.to_bytes()) for s in answers}

        everything = every(f"{prefix}/context/**")
        assert set(everything) == {
            "objects", "objects/a", "objects/b", "zones", "zones/audience", "zones/stage",
            "near", "facing", "tiles", "terminals", "stats",
        }  # fmt: skip
        assert everything["objects/a"]["pose"]["x"] == 100.0 and everything["zones/stage"]["objects"] == ["a", "b"]
        assert set(every(f"{prefix}/context/objects/*")) == {"objects/a", "objects/b"}
        top = {"objects", "zones", "near", "facing", "tiles", "terminals", "stats"}
        assert set(every(f"{prefix}/context/*")) == top


def test_a_clean_stop_ends_every_relation_and_the_next_context_begins_them_again(
    deployment: Deployment, sessions: Callable[[], zenoh.Session], scripted: Callable[..., Any], wait: Any
) -> None:
    # So the history counts no time in a zone while no context ran, and counts again from the restart.
    listener = sessions()
    received: list[Any] = []
    subscriber = listener.declare_subscriber(
        deployment.keys.context_events(), lambda s: received.append(codec.decode(s.payload.to_bytes(), ContextEvent))
    )
    client = sessions()
    prefix = deployment.keys.prefix
    try:
        with ContextAgent(deployment).start(sessions()):
            a, b = scripted("a"), scripted("b")
            a.place(100.0, 100.0, heading=0.0)
            b.place(150.0, 100.0, heading=180.0)
            wait(lambda: len(get_json(client, f"{prefix}/context/near")) == 1, what="a near b")
            wait(lambda: len(get_json(client, f"{prefix}/context/facing")) >= 2, what="a and b facing")
            received.clear()
        wait(lambda: sum(isinstance(e, ZoneLeft) for e in received) >= 2, what="zones ended at the stop")
        kinds = sorted((e.__struct_config__.tag, e.object) for e in received)
        assert ("zone-left", "a") in kinds and ("zone-left", "b") in kinds
        assert ("proximity-ended", "a") in kinds and ("facing-ended", "a") in kinds and ("facing-ended", "b") in kinds
        received.clear()
        with ContextAgent(deployment).start(sessions()) as again:
            again.rebuild()
            wait(lambda: any(isinstance(e, ZoneEntered) for e in received), what="zones announced")
            began = {(e.__struct_config__.tag, e.object) for e in received}
            assert {("zone-entered", "a"), ("zone-entered", "b"), ("proximity-began", "a")} <= began
            assert ("facing-began", "a") in began and ("facing-began", "b") in began
    finally:
        subscriber.undeclare()


def test_derived_events_are_published_in_order(
    deployment: Deployment, sessions: Callable[[], zenoh.Session], scripted: Callable[..., Any], wait: Any
) -> None:
    listener = sessions()
    received: list[Any] = []
    subscriber = listener.declare_subscriber(
        deployment.keys.context_events(), lambda s: received.append(codec.decode(s.payload.to_bytes(), ContextEvent))
    )
    try:
        with ContextAgent(deployment).start(sessions()) as agent:
            a, b = scripted("a"), scripted("b")
            a.place(300.0, 100.0)
            b.place(300.0, 300.0)
            a.place(100.0, 100.0)  # into the stage
            b.place(300.0, 150.0)  # near a? 200 cm: no
            b.place(180.0, 150.0)  # 94 cm from a: near
            wait(lambda: {"zone-entered", "proximity-began"} <= {type_of(e) for e in received}, what="events")
            a.place(100.0, 100.0, heading=90.0)
            b.close()  # b's token goes away
            wait(lambda: "object-lost" in {type_of(e) for e in received}, what="object-lost")
            kinds = [(type_of(e), e.object) for e in received]
            assert ("zone-entered", "a") in kinds and ("object-lost", "b") in kinds
            lost_at = kinds.index(("object-lost", "b"))
            assert ("proximity-ended", "b") in kinds[lost_at:]
            seqs = [e.seq for e in received]
            assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
            assert all(e.hlc for e in received)
            assert agent.published == len(received)
    finally:
        subscriber.undeclare()


def type_of(event: Any) -> str:
    return event.__struct_config__.tag


def test_garbage_is_counted_and_the_agent_goes_on(
    deployment: Deployment, sessions: Callable[[], zenoh.Session], scripted: Callable[..., Any], wait: Any
) -> None:
    keys = deployment.keys
    bad = sessions()
    with ContextAgent(deployment).start(sessions()) as agent:
        bad.put(keys.object_pose("x"), b"not json at all")
        bad.put(keys.object_pose("x"), b'{"type": "pose", "object": "x", "seq": "one"}')
        bad.put(keys.object_events("x"), b'{"type": "no-such-event", "object": "x", "seq": 1, "time": 0}')
        bad.put(keys.floor_events("f1"), b"[1, 2, 3]")
        a = scripted("a")
        a.place(50.0, 50.0)
        put_message(bad, keys.object_pose("someone-else"), a.agent.ring.latest_pose)  # names object a
        wait(lambda: agent.garbage.total == 5, what="five bad samples counted")
        wait(lambda: "a" in agent.state, what="the good pose after the bad ones")
        assert agent.garbage.by_reason["undecodable payload"] == 5
        # samples on different keys arrive in no fixed order: look for the misnamed pose among the recent ones
        misnamed = [(k, r) for k, r in agent.garbage.recent if k.endswith("objects/someone-else/pose")]
        assert len(misnamed) == 1 and "published under object 'someone-else'" in misnamed[0][1]
        stats = agent.query(["stats"], {})
        assert stats["garbage"] == {"undecodable payload": 5} and stats["objects"] == 1


def test_floor_events_fill_tiles(deployment: Deployment, sessions: Callable[[], zenoh.Session], wait: Any) -> None:
    floor = sessions()
    with ContextAgent(deployment).start(sessions()) as agent:
        now, hlc, timestamp = stamp(floor)
        entered = PlayerEntered(object="ada", seq=1, time=now, floor="f1", tile=7, tag="04AB", hlc=hlc)
        put_message(floor, deployment.keys.floor_events("f1"), entered, timestamp=timestamp)
        wait(lambda: agent.query(["tiles"], {}), what="a tile")
        assert agent.query(["tiles"], {}) == [{"floor": "f1", "tile": 7, "player": "ada", "tag": "04AB"}]


def test_rebuild_restores_state_without_any_move(
    deployment: Deployment, sessions: Callable[[], zenoh.Session], scripted: Callable[..., Any]
) -> None:
    a, b = scripted("a"), scripted("b")
    a.place(100.0, 100.0, heading=0.0)
    b.place(150.0, 100.0, heading=180.0)
    with ContextAgent(deployment).start(sessions()) as agent:
        assert agent.rebuild() == 2
        with agent.lock:
            assert agent.state.in_zone("stage") == ["a", "b"]
            assert [(x, y) for x, y, _ in agent.state.near_pairs()] == [("a", "b")]
            assert ("a", "b", "object") in agent.state.facing_pairs()
            assert agent.state.view("a")["alive"] is True


def test_rebuild_takes_the_floors_occupancy(deployment: Deployment, sessions: Callable[[], zenoh.Session]) -> None:
    floor = sessions()
    snapshot = Occupancy(floor="f1", seq=4, time=1.0, tiles=(TileOccupancy(2, "bo", "T9"),))
    key = deployment.keys.floor("f1", "state")
    queryable = floor.declare_queryable(key, lambda q: reply_json(q, key, {"floor": "f1", "occupancy": snapshot}))
    try:
        with ContextAgent(deployment).start(sessions()) as agent:
            agent.rebuild()
            assert agent.query(["tiles"], {}) == [{"floor": "f1", "tile": 2, "player": "bo", "tag": "T9"}]
    finally:
        queryable.undeclare()
