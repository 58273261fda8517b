"""The history store over a real Zenoh router: storing every stream, queries from a plain client, backfill, garbage."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import msgspec
import zenoh

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends.sqlite import SqliteBackend
from roomsense.agents.runtime import put_message, run_agents, stamp
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import ObjectMoved, PlayerEntered, Pose, ZoneEntered

from ...support.replies import get_json


def test_every_stream_is_stored_and_queryable(
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    sqlite_backend: SqliteBackend,
    wait: Any,
) -> None:
    keys = deployment.keys
    client = sessions()
    backend = sqlite_backend
    with HistoryAgent(deployment, backend).start(sessions()):
        a = scripted("a")
        started = time.time()
        for i in range(20):
            a.place(300.0 - 10 * i, 100.0, heading=float(i))
        now, hlc, _ = stamp(client)
        put_message(client, keys.context_events(), ZoneEntered(object="a", seq=1, time=now, zone="stage", hlc=hlc))
        put_message(
            client, keys.floor_events("f1"), PlayerEntered(object="ada", seq=1, time=now, floor="f1", tile=3, tag="T")
        )
        wait(lambda: backend.counts()["events"] >= 3, what="events stored")
        wait(lambda: get_json(client, f"{keys.prefix}/history/objects/a/events?type=zone-entered"), what="zone event")

        published = [m.seq for m in a.agent.ring.snapshot(-1)["messages"]]
        wait(lambda: backend.seqs("a") == published, what="every seq of a")
        trajectory = get_json(client, f"{keys.prefix}/history/objects/a/trajectory?_time=[now(-1h)..]")
        assert trajectory["count"] == 20 and trajectory["rows"][0][1] == 300.0
        columns = get_json(client, f"{keys.prefix}/history/objects/a/trajectory?from={started - 1};format=columns")
        assert columns["x"] == [300.0 - 10 * i for i in range(20)]
        middle = trajectory["rows"][10][0]
        at = get_json(client, f"{keys.prefix}/history/objects/a/at?t={middle}")
        assert at["pose"]["x"] == 200.0
        events = get_json(client, f"{keys.prefix}/history/objects/a/events?from={started - 1}")
        assert {e["type"] for e in events} >= {"object-appeared", "zone-entered"}
        visitors = get_json(client, f"{keys.prefix}/history/zones/stage/objects?_time=[now(-1h)..]")
        assert list(visitors["objects"]) == ["a"] and visitors["objects"]["a"]["seconds"] >= 0
        spent = get_json(client, f"{keys.prefix}/history/objects/a/zones?_time=[now(-1h)..]")
        assert list(spent["zones"]) == ["stage"]
        floor_events = get_json(client, f"{keys.prefix}/history/objects/ada/events?stream=floor")
        assert [e["tile"] for e in floor_events] == [3]
        stats = get_json(client, f"{keys.prefix}/history/stats")
        assert stats["poses"] == 20 and stats["garbage"] == {} and stats["lost"] == 0
        bad = get_json(client, f"{keys.prefix}/history/objects/a/trajectory?_time=[yesterday..]")
        assert "not a time" in bad["error-reply"]["error"]
        unknown = get_json(client, f"{keys.prefix}/history/nope")
        assert "unknown history key 'nope'" in unknown["error-reply"]["error"]
        nobody = get_json(client, f"{keys.prefix}/history/objects/stnad/trajectory")["error-reply"]["error"]
        assert "unknown object 'stnad': no rows of it here (known: " in nobody and "a" in nobody

        # A wildcard get is answered as a Zenoh storage answers it: one reply per key it matches, on that key.
        found = list(client.get(f"{keys.prefix}/history/**", timeout=10.0, consolidation=zenoh.ConsolidationMode.NONE))
        answered = {str(reply.ok.key_expr).removeprefix(f"{keys.prefix}/history/") for reply in found if reply.ok}
        assert {"objects", "stats", "objects/a/trajectory", "objects/a/events", "objects/a/zones"} <= answered
        assert "zones/stage/objects" in answered and not [reply for reply in found if reply.err]
        per_object = list(client.get(f"{keys.prefix}/history/objects/*/zones", timeout=10.0))
        assert {str(reply.ok.key_expr) for reply in per_object if reply.ok} == {
            f"{keys.prefix}/history/objects/a/zones"
        }


def test_duplicates_and_garbage_are_counted(
    deployment: Deployment, sessions: Callable[[], zenoh.Session], sqlite_backend: SqliteBackend, wait: Any
) -> None:
    keys = deployment.keys
    publisher = sessions()
    backend = sqlite_backend
    token = publisher.liveliness().declare_token(keys.agent("object", "p"))  # the publisher speaks for p
    with HistoryAgent(deployment, backend, backfill=False).start(sessions()) as store:
        now, hlc, _ = stamp(publisher)
        pose = Pose(
            object="p",
            seq=1,
            time=now,
            x=1.0,
            y=2.0,
            heading=None,
            sigma_xy=1.0,
            sigma_heading=None,
            readers=("R1",),
            estimator="rigid",
            hlc=hlc,
        )
        for _ in range(3):
            put_message(publisher, keys.object_pose("p"), pose)
        put_message(publisher, keys.object_events("p"), ObjectMoved(object="p", seq=2, time=now, pose=pose))
        put_message(publisher, keys.object_pose("q"), pose)  # p's pose under q's key
        publisher.put(keys.object_pose("p"), b"\xff\xfe garbage")
        publisher.put(keys.object_events("p"), b'{"type": "object-moved", "object": "p"}')
        publisher.put(keys.context_events(), b'{"type": "zone-entered", "object": "p", "seq": 1, "time": 1, "zone": 3}')
        publisher.put(f"{keys.prefix}/objects/p/other", b"{}")
        wait(lambda: store.garbage.total == 5 and store.inserted + store.duplicates == 4, what="samples handled")
        assert store.inserted == 2 and store.duplicates == 2
        assert backend.seqs("p") == [1, 2] and backend.seqs("q") == []
        assert store.stats()["garbage"] == {"undecodable payload": 4, "unexpected key": 1}
        assert (f"{keys.prefix}/objects/q/pose", "undecodable payload: pose of 'p' published under object 'q'") in (
            store.garbage.recent
        )
        # The object streams and context/events are taken by two threads: their garbage may come in either order.
        assert (f"{keys.prefix}/objects/p/other", "unexpected key") in store.garbage.recent
        stats = store.stats()
        assert stats["received"] == 9 and stats["dropped"] == 0 and stats["backfill_requests"] == 0
    token.undeclare()


def test_backfill_on_start_and_after_a_gap(
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    sqlite_backend: SqliteBackend,
    wait: Any,
) -> None:
    a = scripted("a")
    for i in range(30):  # before the store runs: only the ring has these
        a.place(float(i), 10.0)
    backend = sqlite_backend
    with HistoryAgent(deployment, backend, backfill_delay_s=0.05).start(sessions()) as store:
        assert store.backfill_live_objects() == ["a"]
        expected = [m.seq for m in a.agent.ring.snapshot(-1)["messages"]]
        wait(lambda: backend.seqs("a") == expected, what="the ring backfilled on start")
        # a message the store never sees on the wire: it is only in the object's ring
        now, hlc, _ = stamp(a.session)
        missed = msgspec.structs.replace(a.agent.ring.latest_pose, seq=a.agent._next_seq(), time=now, hlc=hlc)
        a.agent.ring.append(missed)
        a.place(500.0, 10.0)  # the next one arrives and shows the gap
        expected = [m.seq for m in a.agent.ring.snapshot(-1)["messages"]]
        wait(lambda: backend.seqs("a") == expected, what="the gap filled from the ring")
        assert store.backfill_requests >= 2 and store.lost == 0 and store.backfilled >= 31


def test_lost_messages_and_agent_restarts_are_told_apart(
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    sqlite_backend: SqliteBackend,
    wait: Any,
) -> None:
    backend = sqlite_backend
    with HistoryAgent(deployment, backend, backfill_delay_s=0.05).start(sessions()) as store:
        small = scripted("small", ring_size=4)
        small.place(1.0, 1.0)
        wait(lambda: backend.seqs("small"), what="the first message")
        for _ in range(10):  # ten messages the store never sees; the ring keeps the last four
            now, hlc, _ = stamp(small.session)
            lost = msgspec.structs.replace(small.agent.ring.latest_pose, seq=small.agent._next_seq(), time=now, hlc=hlc)
            small.agent.ring.append(lost)
        small.place(2.0, 1.0)
        wait(lambda: store.lost > 0, what="lost messages counted")
        assert store.restarts == 0

        first = scripted("again", seq_base=1_000)
        first.place(1.0, 1.0)
        wait(lambda: backend.seqs("again"), what="the first run's message")
        first.close()
        second = scripted("again", seq_base=1_000 + 60_000)  # restarted a minute later
        second.place(1.0, 2.0)
        wait(lambda: store.restarts == 1, what="the restart recognised")
        wait(lambda: len(backend.seqs("again")) >= 3, what="the second run stored")
        assert store.lost == 7  # the small ring's loss only (ten missed, three of them still in the ring)


def test_run_backfills_the_live_objects_and_says_where_it_stores(
    deployment: Deployment, scripted: Callable[..., Any], sqlite_backend: SqliteBackend
) -> None:
    a = scripted("a")
    for i in range(5):
        a.place(float(i), 10.0)
    expected = [m.seq for m in a.agent.ring.snapshot(-1)["messages"]]
    agent = HistoryAgent(deployment, sqlite_backend, backfill_delay_s=0.05)
    said: list[str] = []
    run_agents(agent, duration_s=1.5, announce=said.append)
    assert said[0].startswith(f"deployment {deployment.root} (lab/hist); zenoh ")
    assert said[1:] == [f"history agent main on lab/hist, storing into {sqlite_backend.url}"]
    assert not agent.started
    assert sqlite_backend.seqs("a") == expected
    assert agent.backfill_requests == 1 and agent.backfilled == len(expected)
