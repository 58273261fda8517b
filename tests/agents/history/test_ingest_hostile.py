"""Hostile samples at the history store's ingest over a real router: refused, counted, never stored; real rows are.

The failures of issue 10 (items 2 and 3) as the store saw them: a huge seq with a future time
(which also switched off gap repair), absurd places, negative seqs, bad headings and sigmas,
huge names and lists, a 50 MB pose stored as a 52 MB row, ghost ids, poses for live objects from
other sessions. And the startup race: what a real agent published before the store knew its
token is stored once the token is known.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgspec
import pytest
import zenoh

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends.sqlite import SqliteBackend
from roomsense.agents.runtime import put_message, stamp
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

[history]
batch_rows = 500
batch_ms = 20.0

[agent]
ring_size = 4096
"""
    + CARPET
    + ZONES
    + cart("obj-03")
    + cart("tv")
    + cart("late")
)
"""Three listed objects, no ad-hoc ones; bounds x -100..700, y -100..300 cm."""


@pytest.fixture
def deployment_dir(tmp_path: Path, zenoh_endpoint: str) -> Path:
    return write_deployment(tmp_path / "hostile", HOSTILE.replace("{endpoint}", zenoh_endpoint))


@pytest.fixture
def store(
    deployment: Deployment, sessions: Callable[[], zenoh.Session], sqlite_backend: SqliteBackend
) -> Iterator[HistoryAgent]:
    with HistoryAgent(deployment, sqlite_backend, backfill=False).start(sessions()) as started:
        yield started


def forged(session: zenoh.Session, object_id: str, **fields: Any) -> Pose:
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


def ring_seqs(obj: ScriptedObject) -> list[int]:
    return [m.seq for m in obj.agent.ring.snapshot(-1)["messages"]]


def test_a_huge_seq_is_never_stored_and_gap_repair_stays_on(
    store: HistoryAgent,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    sqlite_backend: SqliteBackend,
    wait: Any,
) -> None:
    keys = store.keys
    obj = scripted("obj-03")
    obj.place(100.0, 100.0)
    spoofer = sessions()
    put_message(spoofer, keys.object_pose("obj-03"), forged(spoofer, "obj-03", seq=2**62, time=4e9))
    put_message(obj.session, keys.object_pose("obj-03"), forged(obj.session, "obj-03", seq=2**62, time=4e9))
    for x in (110.0, 120.0):
        obj.place(x, 100.0)
    wait(lambda: sqlite_backend.seqs("obj-03") == ring_seqs(obj), what="every real message stored")
    wait(lambda: store.garbage.by_reason[reasons.SEQ] == 2, what="both lies refused")
    assert sqlite_backend.last_seqs()["obj-03"] == obj.agent.last_seq  # a restarted store asks since the real one


def test_invalid_poses_of_a_live_object_are_refused_by_reason_and_never_stored(
    store: HistoryAgent, scripted: Callable[..., Any], sqlite_backend: SqliteBackend, wait: Any
) -> None:
    keys = store.keys
    obj = scripted("obj-03")
    obj.place(100.0, 100.0)
    wait(lambda: sqlite_backend.seqs("obj-03") == ring_seqs(obj), what="obj-03's first messages")
    own = obj.session
    key = keys.object_pose("obj-03")
    bad = {
        reasons.BOUNDS: forged(own, "obj-03", x=-99999.0, y=1e9),
        reasons.SEQ: forged(own, "obj-03", seq=-5),
        reasons.HEADING: forged(own, "obj-03", heading=720.0, sigma_xy=-5.0),
        reasons.OVERSIZED: forged(own, "obj-03", quality=tuple(f"q{i}" for i in range(100))),
    }
    for pose in bad.values():
        put_message(own, key, pose)
    put_message(own, key, forged(own, "obj-03", readers=("R" * 1_000_000,)))
    put_message(own, key, forged(own, "obj-03", quality=tuple("q" for _ in range(100_000))))
    put_message(own, key, forged(own, "obj-03", readers=("R" * 50_000_000,)))  # over Zenoh's own limit
    obj.place(150.0, 100.0)
    wait(lambda: sqlite_backend.seqs("obj-03") == ring_seqs(obj), what="the real pose after the bad ones")
    wait(lambda: store.garbage.by_reason[reasons.TOO_LARGE] == 2, what="the large payloads refused")
    for reason in bad:
        assert store.garbage.by_reason[reason] == 1, reason
    assert store.garbage.total == 6  # the 50 MB pose never reached the store
    assert store.ingest.validation_stats()["refused"][reasons.TOO_LARGE] == {"count": 2, "keys": {key: 2}}
    stored = sqlite_backend.trajectory_payloads("obj-03", 0.0, 1e11, 1000)
    assert len(stored) == len([m for m in obj.agent.ring.snapshot(-1)["messages"] if isinstance(m, Pose)])
    assert max(len(payload) for payload in stored) < 1024


def test_ghosts_spoofed_poses_and_a_second_agent_are_refused(
    deployment: Deployment,
    store: HistoryAgent,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    sqlite_backend: SqliteBackend,
    wait: Any,
) -> None:
    keys = store.keys
    obj = scripted("obj-03")
    obj.place(100.0, 100.0)
    wait(lambda: sqlite_backend.seqs("obj-03") == ring_seqs(obj), what="obj-03's first messages")
    spoofer = sessions()
    put_message(spoofer, keys.object_pose("ghost"), forged(spoofer, "ghost"))
    put_message(spoofer, keys.object_pose("obj-03"), forged(spoofer, "obj-03", x=50.0, y=50.0))
    put_message(spoofer, keys.object_pose("tv"), forged(spoofer, "tv"))  # listed, nobody speaks for it
    second_session = sessions()
    second = ScriptedObject(second_session, deployment, "obj-03", exclusive=False)  # one that does not check
    try:
        second.place(300.0, 150.0)
        obj.place(120.0, 100.0)
        wait(lambda: store.garbage.by_reason[reasons.UNKNOWN_OBJECT] == 1, what="the ghost refused")
        wait(lambda: store.garbage.by_reason[reasons.NO_AGENT] == 1, timeout=15.0, what="tv's pose refused")
        wait(lambda: sqlite_backend.seqs("obj-03") == ring_seqs(obj), what="the real object's messages")
        wait(lambda: store.garbage.by_reason[reasons.SPOOFED] >= 2, what="the spoofer and the second agent refused")
        conflicts = store.ingest.validation_stats()["conflicts"]["obj-03"]
        assert conflicts["source"] == str(obj.session.zid())
        assert {str(spoofer.zid()), str(second_session.zid())} <= set(conflicts["others"])
    finally:
        second.close()
    assert sqlite_backend.seqs("ghost") == [] and sqlite_backend.seqs("tv") == []
    assert sqlite_backend.seqs("obj-03") == ring_seqs(obj)


def test_what_an_agent_published_before_its_token_was_known_is_stored(
    deployment: Deployment,
    store: HistoryAgent,
    sessions: Callable[[], zenoh.Session],
    sqlite_backend: SqliteBackend,
    wait: Any,
) -> None:
    session = sessions()
    late = ScriptedObject(session, deployment, "late", liveliness=False)  # its token comes after its first poses
    try:
        late.place(100.0, 100.0)
        late.place(110.0, 100.0)
        wait(lambda: store.ingest.validation_stats()["held"] >= 2, what="the poses held for a token")
        assert sqlite_backend.seqs("late") == []
        token = session.liveliness().declare_token(deployment.keys.agent("object", "late"))
        try:
            wait(lambda: sqlite_backend.seqs("late") == ring_seqs(late), what="the held messages stored")
            assert store.ingest.validation_stats()["held"] == 0 and store.garbage.total == 0
        finally:
            token.undeclare()
    finally:
        late.close()


def test_the_backfills_check_takes_ring_messages_only_from_the_session_that_speaks_for_the_object(
    store: HistoryAgent,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    sqlite_backend: SqliteBackend,
    wait: Any,
) -> None:
    obj = scripted("obj-03")
    obj.place(100.0, 100.0)
    wait(lambda: sqlite_backend.seqs("obj-03") == ring_seqs(obj), what="obj-03 stored, its source known")
    real = obj.agent.ring.latest_pose
    assert real is not None
    own, rogue = str(obj.session.zid()), str(sessions().zid())
    check = store.ingest.check_replayed
    assert check("obj-03", real, own) is None
    assert check("obj-03", real, f"EntityGlobalId {{ zid: {own}, eid: 3 }}") is None  # str(reply.replier_id)
    assert check("obj-03", real, rogue) == reasons.SPOOFED
    assert check("obj-03", msgspec.structs.replace(real, x=-99999.0), own) == reasons.BOUNDS
    assert check("ghost", msgspec.structs.replace(real, object="ghost"), own) == reasons.UNKNOWN_OBJECT
