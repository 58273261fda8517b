"""A real store process on a full disk: the kernel refuses its writes, then the disk has room again.

A small tmpfs or a loop-mounted file system needs root; the kernel's file-size limit does not: ``prlimit`` sets
``RLIMIT_FSIZE`` of the running store process, so every write that would grow its database or WAL fails with
EFBIG (SQLite: a disk I/O error) exactly where a full disk's ENOSPC would, and raising the limit again is the disk
getting room. The store spools within ``[history] spool_rows``, says so in ``history/stats``, and once it can
write again stores what it spooled and asks the object's ring for what it had to drop: every number once.
"""

from __future__ import annotations

import os
import resource
import signal
from pathlib import Path
from typing import Any

import pytest
import zenoh

from roomsense.agents.runtime import load_deployment
from roomsense.protocol.deployment import Deployment

from ...support.network import loopback_config
from ...support.processes import kill_if_running, start_logged
from ...support.replies import get_json
from ...support.rooms import write_deployment, zoned_room
from ...support.scripted import ScriptedObject
from .test_disk import file_seqs, ring_seqs
from .test_restart import store_is_up

pytestmark = pytest.mark.skipif(not hasattr(resource, "prlimit"), reason="prlimit is Linux's")

ROOM = zoned_room("fullproc", "\n[history]\nbatch_rows = 50\nbatch_ms = 10.0\nspool_rows = 200\nhealth_check_s = 0.5\n")


def test_a_store_process_on_a_full_disk_loses_nothing_the_ring_holds(
    tmp_path: Path, zenoh_endpoint: str, wait: Any
) -> None:
    folder = write_deployment(tmp_path / "room", ROOM.format(endpoint=zenoh_endpoint))
    deployment: Deployment = load_deployment(folder)
    db = tmp_path / "db" / "history.sqlite3"
    log = tmp_path / "history.log"
    store = start_logged(log, "agent", "history", "-d", str(folder), "--db", f"sqlite:///{db}")
    session = zenoh.open(loopback_config("client", connect=[zenoh_endpoint]))
    a: ScriptedObject | None = None
    try:
        wait(lambda: store_is_up(session, deployment), timeout=30.0, what="the store")
        a = ScriptedObject(session, deployment, "a")
        for i in range(20):
            a.place(10.0 * i, 50.0)
        wait(lambda: file_seqs(db, "a") == ring_seqs(a), timeout=30.0, what="a's first messages")

        def stats() -> dict[str, Any]:
            found: dict[str, Any] = get_json(session, f"{deployment.keys.prefix}/history/stats")
            return found

        room = max(os.path.getsize(p) for p in (db, Path(f"{db}-wal")) if p.exists())
        limit = (room + 16 * 1024, resource.RLIM_INFINITY)
        resource.prlimit(store.pid, resource.RLIMIT_FSIZE, limit)  # the disk is full beyond this
        for i in range(1500):
            a.place(float(i % 250), 60.0 + i % 2)
        full = wait(lambda: (s := stats())["spool"]["dropped"] > 0 and s, timeout=30.0, what="the spool full")
        assert full["health"].startswith("the database cannot take writes: "), full["health"]
        assert full["spool"]["rows"] == 200 and full["spool"]["limit"] == 200 and full["pending"] >= 200
        assert full["spool"]["oldest"]["object"] == "a"
        resource.prlimit(store.pid, resource.RLIMIT_FSIZE, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
        wait(lambda: file_seqs(db, "a") == ring_seqs(a), timeout=60.0, what="every number of a, once")
        after = stats()
        assert after["health"] == "ok" and after["lost"] == 0 and after["lost_events"] == 0
        assert after["incidents"][0]["source"] == "writes" and after["incidents"][0]["until"] is not None
        store.send_signal(signal.SIGTERM)
        assert store.wait(timeout=20.0) == 0, log.read_text()
        text = log.read_text()
        assert "the spool is full (200 rows) while the database cannot take writes" in text
    finally:
        if a is not None:
            a.close()
        session.close()
        kill_if_running(store)
