"""Random good and hostile samples on the wire: every valid one stored once, every invalid one refused or quarantined.

The samples come from the object's own session (its agent's source), interleaved with the object agent's real
messages: undecodable bytes, a pose naming another object, a seq beyond 64 bits, coordinates that are not
numbers (MessagePack carries NaN and infinity). None of them may be stored or stop the store; each is counted
once, as garbage with its reason (refused at decode or by validation) or in the quarantine.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from typing import Any

import msgspec
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from zenoh import CongestionControl

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends.sqlite import SqliteBackend
from roomsense.agents.runtime import put_message, stamp
from roomsense.protocol.deployment import Deployment

HOSTILE = ("garbage", "other object", "huge seq", "nan", "infinity")

moves = st.lists(
    st.one_of(
        st.tuples(st.just("pose"), st.floats(0.0, 500.0), st.floats(0.0, 150.0)),
        st.tuples(st.sampled_from(HOSTILE), st.just(0.0), st.just(0.0)),
    ),
    min_size=1,
    max_size=25,
)
names = itertools.count()


@pytest.fixture
def store(deployment: Deployment, sessions: Callable[[], zenoh.Session], sqlite_backend: SqliteBackend) -> Any:
    with HistoryAgent(deployment, sqlite_backend, backfill_delay_s=0.05).start(sessions()) as agent:
        yield agent


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(script=moves)
def test_hostile_samples_among_good_ones(
    script: list[tuple[str, float, float]],
    deployment: Deployment,
    store: HistoryAgent,
    scripted: Callable[..., Any],
    sqlite_backend: SqliteBackend,
    wait: Any,
) -> None:
    obj = scripted(f"h{next(names)}")
    keys = deployment.keys
    counted_before = store.garbage.total + store.quarantined
    obj.place(1.0, 1.0)
    # its token and its source are known (its first pose is stored) before anything hostile comes
    wait(lambda: sqlite_backend.seqs(obj.object_id), what="the object's first pose")
    hostile = 0
    # Put like the agent's own publisher (congestion control BLOCK): a plain put may be dropped by Zenoh under load.
    sender = obj.session.declare_publisher(keys.object_pose(obj.object_id), congestion_control=CongestionControl.BLOCK)
    for what, x, y in script:
        if what == "pose":
            obj.place(x, y)
            continue
        hostile += 1
        latest = obj.agent.ring.latest_pose
        now, hlc, timestamp = stamp(obj.session)
        bad = msgspec.structs.replace(latest, seq=obj.agent.last_seq + 1, time=now, hlc=hlc)
        if what == "garbage":
            sender.put(b"\xff\xfe not a pose", timestamp=timestamp)
        elif what == "other object":
            put_message(sender, "", msgspec.structs.replace(bad, object="someone-else"), timestamp=timestamp)
        elif what == "huge seq":
            put_message(sender, "", msgspec.structs.replace(bad, seq=2**63 + 5), timestamp=timestamp)
        else:
            value = math.nan if what == "nan" else math.inf
            put_message(sender, "", msgspec.structs.replace(bad, x=value), fmt="msgpack", timestamp=timestamp)
    sender.undeclare()
    expected = [m.seq for m in obj.agent.ring.snapshot(-1)["messages"]]
    wait(lambda: sqlite_backend.seqs(obj.object_id) == expected, what="every valid message, once")
    wait(
        lambda: store.garbage.total + store.quarantined - counted_before == hostile,
        what=f"the {hostile} hostile samples counted",
    )
    assert store.flush()
    assert store.garbage.total + store.quarantined - counted_before == hostile  # each once
    assert store.store.health.ok and store.lost == 0
