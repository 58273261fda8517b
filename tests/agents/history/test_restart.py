"""kill -9 the history store mid-stream and restart it: every sequence number ends up stored exactly once."""

from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from roomsense.agents.runtime import load_deployment
from roomsense.protocol.deployment import Deployment

from ...support.processes import kill_if_running, start_logged, start_object_agent, terminate_all
from ...support.rooms import CARPET, cart


def start_store(deployment_dir: Path, db: Path, log: Path) -> subprocess.Popen[bytes]:
    return start_logged(log, "-v", "agent", "history", "-d", str(deployment_dir), "--db", f"sqlite:///{db}")


def store_is_up(client: zenoh.Session, deployment: Deployment) -> bool:
    return any(r.ok is not None for r in client.liveliness().get(deployment.keys.agent("history", "main"), timeout=1.0))


def stored_seqs(db: Path, object_id: str) -> list[int]:
    if not db.exists():
        return []
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10.0)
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


def test_kill_9_mid_stream_loses_nothing_and_duplicates_nothing(
    tmp_path: Path,
    deployment_dir: Path,
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    wait: Any,
) -> None:
    objects = [scripted(name) for name in ("a", "b", "c")]
    client = sessions()
    db = tmp_path / "history.sqlite3"
    log = tmp_path / "history.log"
    stop = threading.Event()

    def walk() -> None:
        step = 0
        while not stop.is_set():
            for obj in objects:
                obj.place(10.0 + (step % 300), 50.0, heading=float(step % 360))
            step += 1
            time.sleep(0.005)

    store = start_store(deployment_dir, db, log)
    walker = threading.Thread(target=walk, daemon=True)
    try:
        wait(lambda: store_is_up(client, deployment), timeout=30.0, what="the store's liveliness token")
        walker.start()
        wait(lambda: len(stored_seqs(db, "c")) > 50, timeout=30.0, what="rows committed before the kill")
        store.send_signal(signal.SIGKILL)
        assert store.wait(timeout=10.0) == -signal.SIGKILL
        time.sleep(0.3)  # the stream goes on while no store listens
        store = start_store(deployment_dir, db, log)
        wait(lambda: store_is_up(client, deployment), timeout=30.0, what="the restarted store")
        time.sleep(0.3)
        stop.set()
        walker.join(10.0)
        for obj in objects:
            expected = [m.seq for m in obj.agent.ring.snapshot(-1)["messages"]]
            assert len(expected) < deployment.agent.ring_size, "the ring must hold the whole test stream"

            def all_stored(object_id: str = obj.object_id, wanted: list[int] = expected) -> bool:
                return stored_seqs(db, object_id) == wanted

            wait(all_stored, timeout=30.0, what=f"every seq of {obj.object_id}")
            seqs = stored_seqs(db, obj.object_id)
            assert len(seqs) == len(set(seqs)) == len(expected)
        store.send_signal(signal.SIGTERM)
        assert store.wait(timeout=15.0) == 0, log.read_text()
    finally:
        stop.set()
        kill_if_running(store)


MOVING_ROOM = (
    """
site = "lab"
room = "moving"

[zenoh]
connect = ["{endpoint}"]

[kqml]
enabled = false

[agent]
scan_hz = 25.0
ring_size = 4096

[history]
batch_rows = 200
batch_ms = 20.0

"""
    + CARPET
    + "".join(
        cart(
            name,
            motion=f"{{ waypoints = [[60.0, {y}, 0.0], [240.0, {y}, 90.0]], speed_cm_s = 60.0, dwell_s = 0.0, "
            f"seed = {seed} }}",
        )
        for name, y, seed in (("mover-1", 60.0, 1), ("mover-2", 120.0, 2))
    )
)


def ring_of(client: zenoh.Session, prefix: str, object_id: str) -> dict[str, Any]:
    replies = [r for r in client.get(f"{prefix}/objects/{object_id}/state?since=-1;kind=all", timeout=3.0) if r.ok]
    assert replies, f"no state reply from {object_id}"
    return json.loads(replies[0].ok.payload.to_bytes())


def test_kill_9_mid_stream_with_real_object_agent_processes(
    tmp_path: Path, zenoh_endpoint: str, sessions: Callable[[], zenoh.Session], wait: Any
) -> None:
    folder = tmp_path / "moving"
    folder.mkdir()
    (folder / "deployment.toml").write_text(MOVING_ROOM.replace("{endpoint}", zenoh_endpoint))
    deployment = load_deployment(folder)
    prefix = deployment.keys.prefix
    client = sessions()
    db = tmp_path / "history.sqlite3"
    log = tmp_path / "agents.log"
    movers = ("mover-1", "mover-2")
    agents = [start_object_agent(folder, name, log) for name in movers]
    store = start_store(folder, db, log)
    try:
        wait(lambda: store_is_up(client, deployment), timeout=30.0, what="the store")
        wait(lambda: all(len(stored_seqs(db, m)) > 20 for m in movers), timeout=30.0, what="rows before the kill")
        store.send_signal(signal.SIGKILL)
        assert store.wait(timeout=10.0) == -signal.SIGKILL
        time.sleep(0.5)  # the objects keep moving and publishing while no store listens
        store = start_store(folder, db, log)
        wait(lambda: store_is_up(client, deployment), timeout=30.0, what="the restarted store")
        for mover in movers:
            ring = ring_of(client, prefix, mover)
            expected = [m["seq"] for m in ring["messages"]]
            last = expected[-1]

            def caught_up(object_id: str = mover, wanted: list[int] = expected, upto: int = last) -> bool:
                return [s for s in stored_seqs(db, object_id) if s <= upto] == wanted

            wait(caught_up, timeout=30.0, what=f"every seq of {mover} up to {last}")
            seqs = stored_seqs(db, mover)
            assert len(seqs) == len(set(seqs)), "a sequence number is stored twice"
            assert seqs[0] == ring["oldest"], "the first message is missing"
        store.send_signal(signal.SIGTERM)
        assert store.wait(timeout=15.0) == 0, log.read_text()
    finally:
        terminate_all((*agents, store))
