"""The PostgreSQL backend against a real server (``ROOMSENSE_POSTGRES_URL``), in a throw-away schema.

Skipped, with the reason, when psycopg is not installed or no server is reachable.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from typing import Any

import msgspec
import pytest

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends.postgres import PostgresBackend
from roomsense.agents.history.errors import BackendUnavailable, StorageError
from roomsense.agents.history.queries import HistoryQueries
from roomsense.agents.history.records import event_row, pose_row
from roomsense.protocol import codec
from roomsense.protocol.messages import Pose, ZoneEntered, ZoneLeft

psycopg = pytest.importorskip("psycopg", reason="psycopg is not installed (pip install 'roomsense[postgres]')")
pytestmark = pytest.mark.postgres

URL = os.environ.get("ROOMSENSE_POSTGRES_URL", "postgresql://postgres@127.0.0.1:5432/postgres")


@pytest.fixture
def backend() -> Iterator[PostgresBackend]:
    schema = f"roomsense_test_{uuid.uuid4().hex[:12]}"
    try:
        with psycopg.connect(URL, autocommit=True, connect_timeout=3) as admin:
            admin.execute(f"CREATE SCHEMA {schema}")
    except psycopg.OperationalError as exc:
        pytest.skip(f"no PostgreSQL server reachable at {URL} (set ROOMSENSE_POSTGRES_URL): {exc}")
    separator = "&" if "?" in URL else "?"
    try:
        store = PostgresBackend(f"{URL}{separator}options=-csearch_path%3D{schema}")
    except BackendUnavailable as exc:
        pytest.skip(str(exc))
    yield store
    store.close()
    with psycopg.connect(URL, autocommit=True) as admin:
        admin.execute(f"DROP SCHEMA {schema} CASCADE")


def pose(seq: int, t: float) -> Pose:
    return Pose(
        object="a",
        seq=seq,
        time=t,
        x=float(seq),
        y=0.0,
        heading=None,
        sigma_xy=1.0,
        sigma_heading=None,
        readers=("R1",),
        estimator="rigid",
    )


def test_idempotent_writes_and_queries(backend: Any) -> None:
    poses = [pose(seq, 100.0 + seq) for seq in range(50)]
    rows = [pose_row(p, codec.encode(p), p.time) for p in poses]
    zone_events = [
        ZoneEntered(object="a", seq=1, time=110.0, zone="stage"),
        ZoneLeft(object="a", seq=2, time=130.0, zone="stage"),
    ]
    rows += [event_row("context", "context", e, codec.encode(e), e.time) for e in zone_events]
    assert backend.write(rows) == (52, 0, 0)
    assert backend.write(rows[:10]) == (0, 10, 0)
    assert backend.seqs("a") == list(range(50))
    assert backend.last_seqs() == {"a": 49}
    queries = HistoryQueries(backend)
    trajectory = msgspec.json.decode(queries.answer(["objects", "a", "trajectory"], {"_time": "[110..119]"}))
    assert trajectory["count"] == 10 and trajectory["rows"][0][:3] == [110.0, 10.0, 0.0]
    at = msgspec.json.decode(queries.answer(["objects", "a", "at"], {"t": "125.5"}))
    assert at["pose"]["seq"] == 25
    spent = msgspec.json.decode(queries.answer(["objects", "a", "zones"], {"from": "0", "to": "200"}, now=1e9))
    assert spent["zones"]["stage"]["seconds"] == pytest.approx(20.0)


def test_history_agent_on_postgres(backend: Any, deployment: Any, sessions: Any, scripted: Any, wait: Any) -> None:
    client = sessions()
    with HistoryAgent(deployment, backend).start(sessions()) as store:
        walker = scripted("w")
        for i in range(10):
            walker.place(10.0 * i, 5.0)
        expected = [m.seq for m in walker.agent.ring.snapshot(-1)["messages"]]
        wait(lambda: backend.seqs("w") == expected, what="every seq of w in PostgreSQL")
        replies = list(client.get(f"{deployment.keys.prefix}/history/objects/w/trajectory?_time=[now(-1h)..]"))
        body = msgspec.json.decode(replies[0].ok.payload.to_bytes())
        assert [row[1] for row in body["rows"]] == [10.0 * i for i in range(10)]
        assert store.garbage.total == 0
        assert store.describe().endswith(f"storing into {backend.redacted_url}") and "@" in backend.url
        assert backend.redacted_url.startswith("postgresql://…@") and "postgres@" not in backend.redacted_url


def test_a_row_postgresql_refuses_is_quarantined_and_the_batch_commits(backend: Any) -> None:
    rows = [pose_row(p, codec.encode(p), p.time) for p in (pose(1, 101.0), pose(2, 102.0), pose(3, 103.0))]
    poisoned = [rows[0], rows[1]._replace(seq=2**63), rows[1]._replace(x=5e6), rows[2]]  # ours, and the server's
    with backend._writer.cursor() as cur:  # the server itself refuses x beyond 1e6 from now on
        cur.execute("ALTER TABLE poses ADD CONSTRAINT x_in_the_room CHECK (x < 1e6)")
    backend._writer.commit()
    assert backend.write(poisoned) == (2, 0, 2)
    assert backend.seqs("a") == [1, 3]
    servers, ours = [row[9] for row in backend.quarantined(10)]  # newest first: the server refused it later
    assert ours == f"seq {2**63} is outside the 64-bit integer range a database stores"
    assert servers.startswith('the database refused it: CheckViolation: new row for relation "poses" violates')
    assert backend.write([rows[1]]) == (1, 0, 0)  # no transaction was left aborted
    assert backend.counts() == {"poses": 3, "events": 0, "quarantine": 2}


def test_a_lost_connection_is_a_storage_error_and_a_reopen_connects_again(backend: Any) -> None:
    rows = [pose_row(p, codec.encode(p), p.time) for p in (pose(1, 101.0), pose(2, 102.0))]
    assert backend.write(rows[:1]) == (1, 0, 0) and backend.problem() is None
    with psycopg.connect(URL, autocommit=True) as admin:
        admin.execute("SELECT pg_terminate_backend(%s)", (backend._writer.info.backend_pid,))
    with pytest.raises(StorageError, match="writing 1 rows failed"):
        backend.write(rows[1:])
    problem = backend.problem()
    assert problem is not None and problem.kind == "unreachable"
    assert backend.reopen() == (False, {})
    assert backend.problem() is None
    assert backend.write(rows[1:]) == (1, 0, 0) and backend.seqs("a") == [1, 2]
