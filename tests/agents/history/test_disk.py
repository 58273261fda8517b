"""Disk trouble is loud and bounded: a deleted, replaced or unwritable database, a full disk, a close on a full disk.

Failure 4 of the hostile-samples issue: with the SQLite file removed while running, the store went on "inserting"
into the unlinked file and answering from it; after a restart all earlier history was gone. Failure 5: on a full
disk rows piled up in memory, ``pending`` showed a fraction of what waited, and at close the store gave up on
thousands of rows with one line.

A full disk here is SQLite's own answer: ``PRAGMA max_page_count`` makes it answer SQLITE_FULL exactly as a full
disk does (``test_full_disk_process.py`` does it to a real store process with the kernel's file-size limit).
"""

from __future__ import annotations

import logging
import os
import sqlite3
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh
from zenoh import CongestionControl

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends.sqlite import SqliteBackend
from roomsense.agents.runtime import put_message, stamp
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import Pose, ZoneEntered

from ...support.replies import get_json


def ring_seqs(obj: Any) -> list[int]:
    return [m.seq for m in obj.agent.ring.snapshot(-1)["messages"]]


def file_seqs(path: Path, object_id: str) -> list[int]:
    """The numbers of ``object_id`` in the SQLite file at ``path``, read by a connection of its own."""
    if not path.exists():
        return []
    conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=10.0)
    try:
        return [
            seq
            for (seq,) in conn.execute(
                "SELECT seq FROM poses WHERE object = ? UNION ALL"
                " SELECT seq FROM events WHERE stream = 'object' AND source = ? ORDER BY 1",
                (object_id, object_id),
            )
        ]
    except sqlite3.OperationalError:
        return []
    finally:
        conn.close()


@pytest.fixture
def db_path(tmp_path: Path) -> Path:
    return tmp_path / "var" / "history.sqlite3"


@pytest.fixture
def backend(db_path: Path) -> Iterator[SqliteBackend]:
    made = SqliteBackend(f"sqlite:///{db_path}")
    yield made
    made.close()


def stats_of(client: zenoh.Session, deployment: Deployment) -> dict[str, Any]:
    stats: dict[str, Any] = get_json(client, f"{deployment.keys.prefix}/history/stats")
    return stats


def test_a_deleted_database_is_recreated_said_and_refilled_from_the_rings(
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    backend: SqliteBackend,
    db_path: Path,
    wait: Any,
    caplog: pytest.LogCaptureFixture,
) -> None:
    client = sessions()
    with HistoryAgent(deployment, backend, backfill_delay_s=0.05).start(sessions()):
        a = scripted("a")
        for i in range(10):
            a.place(10.0 * i, 50.0)
        now, _, _ = stamp(client)
        context_out = client.declare_publisher(
            deployment.keys.context_events(), congestion_control=CongestionControl.BLOCK
        )
        put_message(context_out, "", ZoneEntered(object="a", seq=1, time=now, zone="stage"))
        context_out.undeclare()
        wait(lambda: file_seqs(db_path, "a") == ring_seqs(a), what="a's first messages stored")
        wait(lambda: stats_of(client, deployment)["events"] >= 2, what="the context event stored")
        held = stats_of(client, deployment)
        assert held["health"] == "ok" and held["incidents"] == []
        with caplog.at_level(logging.ERROR, logger="roomsense.agents.history.store"):
            db_path.unlink()
            for i in range(5):  # these go into the unlinked file until the store notices
                a.place(100.0 + 10.0 * i, 50.0)
            incident = wait(
                lambda: stats_of(client, deployment)["incidents"], timeout=15.0, what="the deletion noticed"
            )
            wait(lambda: file_seqs(db_path, "a") == ring_seqs(a), timeout=15.0, what="the new file refilled")
        assert incident[0]["source"] == "database"
        assert incident[0]["problem"] == f"the database file {db_path} was deleted"
        events = 1 + sum(not isinstance(m, Pose) for m in a.agent.ring.snapshot(-1)["messages"])  # a's and zone's
        action = (  # what the unlinked file held, the five poses written into it after the deletion too
            f"the 15 poses and {events} events it held are gone with it; a new database is open at"
            f" sqlite:///{db_path}, and what the object agents' rings still hold is put back"
        )
        assert incident[0]["action"] == action and incident[0]["until"] is not None
        said = [r.getMessage() for r in caplog.records if r.levelno == logging.ERROR]
        assert f"history store: the database file {db_path} was deleted; opening it again" in said
        assert f"history store: the database file {db_path} was deleted: {action}" in said
        stats = stats_of(client, deployment)
        assert stats["health"] == "ok" and stats["poses"] == 15 and stats["lost"] == 0
        a.place(300.0, 50.0)  # and the store goes on in the new file
        wait(lambda: file_seqs(db_path, "a") == ring_seqs(a), what="a later message in the new file")


def test_a_replaced_database_is_opened_and_what_the_rings_hold_put_back(
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    backend: SqliteBackend,
    db_path: Path,
    tmp_path: Path,
    wait: Any,
) -> None:
    from .test_quarantine import make_pose, row_of

    restored = SqliteBackend(f"sqlite:///{tmp_path}/restored.sqlite3")
    restored.write([row_of(make_pose("z", seq)) for seq in (1, 2, 3)])
    restored.close()
    client = sessions()
    with HistoryAgent(deployment, backend, backfill_delay_s=0.05).start(sessions()):
        a = scripted("a")
        for i in range(5):
            a.place(10.0 * i, 50.0)
        wait(lambda: file_seqs(db_path, "a") == ring_seqs(a), what="a stored")
        os.replace(tmp_path / "restored.sqlite3", db_path)
        incidents = wait(lambda: stats_of(client, deployment)["incidents"], timeout=15.0, what="the swap noticed")
        assert incidents[0]["problem"] == f"the database file {db_path} was replaced by another file"
        wait(lambda: file_seqs(db_path, "a") == ring_seqs(a), timeout=15.0, what="a put back into the replacement")
        assert file_seqs(db_path, "z") == [1, 2, 3]  # the replacement's own rows stay
        assert stats_of(client, deployment)["health"] == "ok"


def read_only(path: Path, on: bool) -> None:
    """Make ``path`` unwritable for this process, or writable again: immutable for root (whom no mode stops)."""
    if os.geteuid() == 0:
        subprocess.run(["chattr", "+i" if on else "-i", str(path)], check=True)
    else:
        path.chmod(0o444 if on else 0o644)


def test_an_unwritable_database_is_reported_until_it_is_writable_again(
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    backend: SqliteBackend,
    db_path: Path,
    wait: Any,
) -> None:
    client = sessions()
    with HistoryAgent(deployment, backend).start(sessions()):
        a = scripted("a")
        a.place(1.0, 1.0)
        wait(lambda: file_seqs(db_path, "a") == ring_seqs(a), what="a stored")
        read_only(db_path, True)
        try:
            health = wait(
                lambda: stats_of(client, deployment)["health"] != "ok" and stats_of(client, deployment)["health"],
                timeout=15.0,
                what="the unwritable file noticed",
            )
            assert str(health).startswith(
                f"the database file {db_path} is not writable any more (writes go on through the open file;"
                " a restart could not open it for writing) (since "
            )
        finally:
            read_only(db_path, False)
        wait(lambda: stats_of(client, deployment)["health"] == "ok", timeout=15.0, what="writable again")
        stats = stats_of(client, deployment)
        assert [(i["source"], i["action"]) for i in stats["incidents"]] == [("database", "fine again")]
        a.place(2.0, 1.0)
        wait(lambda: file_seqs(db_path, "a") == ring_seqs(a), what="a's next message stored")


def fill_up(backend: SqliteBackend) -> None:
    """SQLite answers SQLITE_FULL, exactly as on a full disk, as soon as the database would grow."""
    writer = backend._writer
    assert writer is not None
    pages = writer.execute("PRAGMA page_count").fetchone()[0]
    writer.execute(f"PRAGMA max_page_count = {pages}")


def free_up(backend: SqliteBackend) -> None:
    writer = backend._writer
    assert writer is not None
    writer.execute("PRAGMA max_page_count = 1073741823")


def test_a_full_disk_spools_within_its_bound_says_what_it_drops_and_refills_the_gaps(
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    backend: SqliteBackend,
    db_path: Path,
    wait: Any,
) -> None:
    client = sessions()
    assert deployment.history.spool_rows == 100
    with HistoryAgent(deployment, backend, backfill_delay_s=0.05).start(sessions()) as store:
        a = scripted("a")
        for i in range(5):
            a.place(10.0 * i, 50.0)
        wait(lambda: file_seqs(db_path, "a") == ring_seqs(a), what="a's first messages")
        fill_up(backend)
        for i in range(300):
            a.place(float(i % 200), 60.0 + i % 2)
        published = len(ring_seqs(a))

        def everything_in() -> dict[str, Any] | None:
            found = stats_of(client, deployment)
            return found if found["received"] >= published and found["pending"] == 100 else None

        stats = wait(everything_in, timeout=15.0, what="every sample in, the spool full")
        stored = file_seqs(db_path, "a")
        waiting = [seq for seq in ring_seqs(a) if seq not in stored]
        assert stats["health"].startswith("the database cannot take writes: database or disk is full (SQLITE_FULL)")
        assert stats["spool"]["rows"] == 100 and stats["spool"]["limit"] == 100
        assert stats["pending"] == 100  # every row that waits, and only those
        assert stats["spool"]["oldest"]["object"] == "a" and stats["spool"]["oldest"]["seq"] == waiting[0]
        # a backfill that ran as the disk filled up may have dropped a few numbers a second time
        assert stats["spool"]["dropped"] >= len(waiting) - 100 and store.store.lost_events == 0
        free_up(backend)
        wait(lambda: file_seqs(db_path, "a") == ring_seqs(a), timeout=20.0, what="the spool written, the rest refilled")
        stats = stats_of(client, deployment)
        assert stats["health"] == "ok" and stats["pending"] == 0 and stats["spool"]["rows"] == 0
        assert stats["lost"] == 0 and stats["lost_events"] == 0
        assert stats["incidents"][0]["source"] == "writes"
        assert stats["incidents"][0]["action"] == "writes work again; the spool was written"


def test_closing_on_a_full_disk_says_what_it_leaves_and_the_next_start_fetches_it(
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    backend: SqliteBackend,
    db_path: Path,
    wait: Any,
    caplog: pytest.LogCaptureFixture,
) -> None:
    a = scripted("a")
    store = HistoryAgent(deployment, backend, backfill_delay_s=0.05).start(sessions())
    try:
        a.place(1.0, 1.0)
        wait(lambda: file_seqs(db_path, "a") == ring_seqs(a), what="a's first message")
        fill_up(backend)
        for i in range(40):
            a.place(2.0 + i, 1.0)
        unstored = len(ring_seqs(a)) - len(file_seqs(db_path, "a"))
        wait(lambda: store.store.pending >= unstored, what="the rows in the spool")
        with caplog.at_level(logging.ERROR):
            store.close()
    finally:
        store.close()
    said = [r.getMessage() for r in caplog.records if "closing with" in r.getMessage()]
    assert len(said) == 1
    waiting = int(said[0].split()[4])  # what waited at the end (a backfill may have added a few again)
    assert waiting >= unstored and said[0].startswith(f"history store: closing with {waiting} rows not stored (")
    assert said[0].endswith(
        f"{waiting} rows of 1 objects (a: {waiting}) are left to their agents' rings, which the next start asks"
        " from the last stored number while they still hold them; 0 context and floor events are lost"
    )
    free_up(backend)
    with HistoryAgent(deployment, backend, backfill_delay_s=0.05).start(sessions()) as again:
        assert again.backfill_live_objects() == ["a"]
        wait(lambda: file_seqs(db_path, "a") == ring_seqs(a), what="the next start fetched them")
