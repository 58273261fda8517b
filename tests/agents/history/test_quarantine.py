"""Rows the store cannot take are quarantined with their reason; the rest of their batch commits, the store goes on.

Failure 1 of the hostile-samples issue: one pose with ``seq`` >= 2**63 made SQLite raise ``OverflowError`` (not an
``sqlite3.Error``), the transaction stayed open and every later batch failed with "cannot start a transaction
within a transaction": nothing was stored any more.
"""

from __future__ import annotations

import itertools
import math
import sqlite3
from collections.abc import Callable, Iterator
from typing import Any

import msgspec
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends.sqlite import SqliteBackend
from roomsense.agents.history.queries import HistoryQueries
from roomsense.agents.history.records import EventRow, PoseRow, event_row, pose_row, row_problem
from roomsense.agents.history.store import HistoryStore
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import ObjectPlaced, Pose

from ...support.replies import get_json


def make_pose(object_id: str, seq: int, t: float = 100.0) -> Pose:
    return Pose(
        object=object_id,
        seq=seq,
        time=t,
        x=10.0,
        y=20.0,
        heading=None,
        sigma_xy=1.0,
        sigma_heading=None,
        readers=("R1",),
        estimator="rigid",
    )


def row_of(pose: Pose) -> PoseRow:
    return pose_row(pose, codec.encode(pose), pose.time + 0.5)


@pytest.fixture
def store(sqlite_backend: SqliteBackend) -> Iterator[HistoryStore]:
    made = HistoryStore(sqlite_backend, batch_rows=10, batch_ms=5.0, spool_rows=1000)
    made.open()
    yield made
    made.close()


def test_a_seq_beyond_64_bits_is_quarantined_and_the_store_goes_on(
    store: HistoryStore, sqlite_backend: SqliteBackend
) -> None:
    poisoned = [row_of(make_pose("a", 1)), row_of(make_pose("a", 2**63)), row_of(make_pose("a", 3))]
    store.submit(poisoned)
    store.submit([row_of(make_pose("b", 1))])
    assert store.flush(timeout=10.0), "the store is wedged"
    assert sqlite_backend.seqs("a") == [1, 3] and sqlite_backend.seqs("b") == [1]
    store.submit([row_of(make_pose("a", 4))])  # and later batches commit too
    assert store.flush(timeout=10.0)
    assert sqlite_backend.seqs("a") == [1, 3, 4]
    assert store.inserted == 4 and store.quarantined == 1 and store.health.ok
    listed = msgspec.json.decode(HistoryQueries(sqlite_backend).answer(["quarantine"], {}))
    assert len(listed) == 1
    entry = listed[0]
    assert (entry["stream"], entry["source"], entry["object"], entry["seq"]) == ("object", "a", "a", str(2**63))
    assert entry["reason"] == f"seq {2**63} is outside the 64-bit integer range a database stores"
    assert entry["arrival"] == 100.5 and entry["size"] == len(poisoned[1].payload) and not entry["truncated"]
    assert msgspec.json.decode(entry["payload"])["seq"] == 2**63
    assert sqlite_backend.counts() == {"poses": 4, "events": 0, "quarantine": 1}


def test_a_row_the_database_itself_refuses_is_found_one_row_at_a_time(sqlite_backend: SqliteBackend) -> None:
    big = make_pose("a", 2)
    big_row = pose_row(big, codec.encode(big) + b" " * 500, 1.0)  # SQLite's length limit refuses it
    assert row_problem(big_row) is None  # nothing the store's own check sees
    writer = sqlite_backend._writer
    assert writer is not None
    writer.setlimit(sqlite3.SQLITE_LIMIT_LENGTH, 400)
    try:
        result = sqlite_backend.write([row_of(make_pose("a", 1)), big_row, row_of(make_pose("a", 3))])
    finally:
        writer.setlimit(sqlite3.SQLITE_LIMIT_LENGTH, 1_000_000_000)
    assert result == (2, 0, 1)
    assert sqlite_backend.seqs("a") == [1, 3]
    (_qid, _at, stream, _source, object_id, seq, _arrival, size, _payload, reason) = sqlite_backend.quarantined(10)[0]
    assert (stream, object_id, seq, size) == ("object", "a", "2", len(big_row.payload))
    assert reason == (
        "the database refused it: DataError: string or blob too big"
        " (its payload is not kept: string or blob too big)"  # the limit refuses it in the quarantine too
    )
    assert sqlite_backend.write([row_of(make_pose("a", 4))]) == (1, 0, 0)  # no transaction was left open


def test_the_quarantine_keeps_its_latest_rows(sqlite_backend: SqliteBackend, monkeypatch: pytest.MonkeyPatch) -> None:
    from roomsense.agents.history import quarantine

    monkeypatch.setattr(quarantine, "KEEP", 5)
    for seq in range(8):
        sqlite_backend.write([row_of(make_pose("a", 2**64 + seq))])
    kept = sqlite_backend.quarantined(100)
    assert [row[5] for row in kept] == [str(2**64 + seq) for seq in range(7, 2, -1)]
    listed = msgspec.json.decode(HistoryQueries(sqlite_backend).answer(["quarantine"], {"limit": "2"}))
    assert [entry["seq"] for entry in listed] == [str(2**64 + 7), str(2**64 + 6)]


# ---------------------------------------------------------------- the property: nothing valid lost, nothing wedged

texts = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), min_size=1, max_size=12)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
seqs = st.integers(min_value=-(2**63), max_value=2**63 - 1)
payloads = st.binary(max_size=64)

valid_poses = st.builds(
    PoseRow,
    object=st.sampled_from(["a", "b", "c", "ü"]),
    seq=st.one_of(st.integers(0, 40), st.sampled_from([-(2**63), 2**63 - 1])),
    t_obs=finite,
    t_arr=finite,
    x=finite,
    y=finite,
    heading=st.one_of(st.none(), finite),
    sigma_xy=finite,
    estimator=texts,
    payload=payloads,
    room=st.sampled_from(["", "east", "west"]),
)
valid_events = st.builds(
    EventRow,
    stream=st.sampled_from(["object", "context", "floor"]),
    source=st.sampled_from(["a", "context", "f1"]),
    object=st.sampled_from(["a", "b"]),
    seq=st.integers(0, 40),
    kind=st.sampled_from(["object-placed", "zone-entered", "player-left"]),
    t_obs=finite,
    t_arr=finite,
    ref=st.one_of(st.none(), texts),
    payload=payloads,
    room=st.sampled_from(["", "east", "west"]),
)
bad_values = {
    "seq": st.one_of(
        st.integers(min_value=2**63, max_value=2**70),
        st.integers(max_value=-(2**63) - 1, min_value=-(2**70)),
        st.none(),
        st.text(max_size=3),
        st.floats(),
    ),
    "t_obs": st.one_of(st.sampled_from([math.nan, math.inf, -math.inf]), st.none(), st.text(max_size=3)),
    "x": st.one_of(st.sampled_from([math.nan, math.inf]), st.none(), st.binary(max_size=2)),
    "object": st.one_of(st.just(""), st.just("a\x00b"), st.just("\ud800"), st.none(), st.integers()),
    "payload": st.one_of(st.text(max_size=5), st.none(), st.lists(st.integers(), max_size=2)),
    "room": st.one_of(st.just("a\x00b"), st.just("\ud800"), st.none(), st.integers()),
}


@st.composite
def ill_typed(draw: Any) -> object:
    kind = draw(st.sampled_from(["pose", "event", "stranger"]))
    if kind == "stranger":
        return draw(st.one_of(st.tuples(st.integers(), st.text(max_size=3)), st.none(), st.integers(), st.text()))
    base = draw(valid_poses if kind == "pose" else valid_events)
    field = draw(st.sampled_from([f for f in bad_values if f in base._fields]))
    return base._replace(**{field: draw(bad_values[field])})


@st.composite
def batches(draw: Any) -> list[list[tuple[bool, object]]]:
    """Batches of ``(meant to be valid, row)``."""
    rows = draw(
        st.lists(
            st.one_of(
                st.tuples(st.just(True), st.one_of(valid_poses, valid_events)),
                st.tuples(st.just(False), ill_typed()),
            ),
            max_size=60,
        )
    )
    cuts = sorted(draw(st.lists(st.integers(0, len(rows)), max_size=4)))
    bounds = [0, *cuts, len(rows)]
    return [rows[lo:hi] for lo, hi in itertools.pairwise(bounds)]


def key(row: PoseRow | EventRow) -> tuple[Any, ...]:
    """What a row is unique on: an object's rows whatever their room, context and floor events per room."""
    if type(row) is PoseRow:
        return ("pose", row.object, row.seq)
    return ("event", row.stream, row.source, row.object, row.seq, "" if row.stream == "object" else row.room)


def stored_keys(backend: SqliteBackend) -> list[tuple[Any, ...]]:
    poses = backend._rows("SELECT 'pose', object, seq FROM poses")
    events = backend._rows(
        "SELECT 'event', stream, source, object, seq, CASE WHEN stream = 'object' THEN '' ELSE room END FROM events"
    )
    return sorted(map(tuple, poses + events), key=repr)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(submitted=batches())
def test_every_valid_row_is_stored_once_and_every_invalid_one_quarantined(
    tmp_path_factory: pytest.TempPathFactory, submitted: list[list[tuple[bool, object]]]
) -> None:
    folder = tmp_path_factory.mktemp("property")
    backend = SqliteBackend(f"sqlite:///{folder}/history.sqlite3")
    store = HistoryStore(backend, batch_rows=7, batch_ms=2.0, spool_rows=10_000)
    store.open()
    try:
        for batch in submitted:
            store.submit([row for _, row in batch])  # type: ignore[misc]
        assert store.flush(timeout=30.0), "the store is wedged"
        valid: list[Any] = [row for batch in submitted for meant, row in batch if meant]
        invalid = [row for batch in submitted for meant, row in batch if not meant]
        first = {key(row): row for row in reversed(valid)}  # the first of each key is the one stored
        assert stored_keys(backend) == sorted(first, key=repr)
        assert store.inserted == len(first) and store.duplicates == len(valid) - len(first)
        assert store.quarantined == len(invalid) and store.health.ok
        quarantined = backend.quarantined(10_000)
        assert len(quarantined) == len(invalid) and all(entry[9] for entry in quarantined)
        for row in first.values():  # stored as given
            if type(row) is PoseRow:
                stored = backend._rows(
                    "SELECT payload, x, heading, room FROM poses WHERE object = ? AND seq = ?", (row.object, row.seq)
                )
                assert stored == [(row.payload, row.x, row.heading, row.room)]
    finally:
        store.close()
        backend.close()


def test_events_and_poses_in_one_poisoned_batch(store: HistoryStore, sqlite_backend: SqliteBackend) -> None:
    placed = ObjectPlaced(object="a", seq=5, time=105.0, pose=make_pose("a", 4))
    good_event = event_row("object", "a", placed, codec.encode(placed), 106.0)
    bad_event = good_event._replace(seq=-(2**64))
    store.submit([row_of(make_pose("a", 4)), bad_event, good_event, None])  # type: ignore[list-item]
    assert store.flush(timeout=10.0)
    assert sqlite_backend.seqs("a") == [4, 5]
    reasons = sorted(row[9] for row in sqlite_backend.quarantined(10))
    assert reasons == [
        "not a history row: NoneType",
        f"seq {-(2**64)} is outside the 64-bit integer range a database stores",
    ]


def test_the_agent_answers_its_quarantine_and_counts_it(
    deployment: Deployment, sessions: Callable[[], zenoh.Session], sqlite_backend: SqliteBackend, wait: Any
) -> None:
    client = sessions()
    prefix = deployment.keys.prefix
    with HistoryAgent(deployment, sqlite_backend, backfill=False).start(sessions()) as agent:
        agent.store.submit([row_of(make_pose("a", 1)), row_of(make_pose("a", 2**63)), row_of(make_pose("a", 2))])
        wait(lambda: get_json(client, f"{prefix}/history/stats")["quarantined"] == 1, what="the row quarantined")
        stats = get_json(client, f"{prefix}/history/stats")
        assert stats["inserted"] == 2 and stats["quarantine"] == 1 and stats["health"] == "ok"
        [entry] = get_json(client, f"{prefix}/history/quarantine?limit=5")
        assert entry["seq"] == str(2**63) and entry["reason"].startswith(f"seq {2**63} is outside")
        bad = get_json(client, f"{prefix}/history/quarantine?limit=0")
        assert bad == {"error-reply": {"error": "parameter limit=0 must be between 1 and 10000"}}
