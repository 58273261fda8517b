"""The soak: a room of 20 object agents under ``roomsense up`` through kill -9 of its stores and a router restart.

For ``ROOMSENSE_SOAK_S`` seconds (default 60) after the room is up, 20 object agents on simulated
readers move and publish; a quarter of the way in the history store is killed with ``kill -9``
(``up`` restarts it), half way the router is killed and started again, three quarters of the way
the context agent is killed (``up`` restarts it). Then:

* the context is complete: every object, alive, with a pose at least as new as the one its own
  agent held a moment before;
* a ``roomsense kqml`` subscriber started before the faults still prints, having reconnected;
* after Ctrl-C (``up`` stops the objects first and the history store last), every sequence number
  each object agent published is stored exactly once. What an agent published is what its state
  ring holds (asked for just before the stop; the ring is large enough to hold the whole run),
  plus what it published after that question, as a plain Zenoh client saw it on the bus.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
import zenoh

from ..support.network import free_port, loopback_config
from ..support.processes import kill_if_running, start_logged
from ..support.rooms import CARPET, cart, write_deployment
from ..support.waiting import wait_for

SOAK_S = float(os.environ.get("ROOMSENSE_SOAK_S", "60"))
OBJECTS = [f"obj-{n:02d}" for n in range(1, 21)]
RING_SIZE = 8192
PREFIX = "lab/soak"


def soak_room(endpoint: str) -> str:
    """20 carts crossing one carpet back and forth, each on a path of its own."""
    carts = "".join(
        cart(
            name,
            motion=f"{{ waypoints = [[{60 + 8 * (n % 5)}.0, {50 + 20 * (n % 4)}.0, 0.0],"
            f" [{240 - 8 * (n % 5)}.0, {130 - 20 * (n % 4)}.0, 90.0]], speed_cm_s = 30.0, dwell_s = 0.5,"
            f" seed = {n} }}",
        )
        for n, name in enumerate(OBJECTS, 1)
    )
    return f"""
site = "lab"
room = "soak"

[zenoh]
connect = ["{endpoint}"]

[agent]
scan_hz = 10.0
ring_size = {RING_SIZE}
{CARPET}{carts}"""


class Output:
    """A process's output lines, collected by a thread."""

    def __init__(self, stream: Any) -> None:
        self.lines: list[str] = []
        threading.Thread(target=self._collect, args=(stream,), daemon=True).start()

    def _collect(self, stream: Any) -> None:
        for line in stream:
            self.lines.append(line.rstrip("\n"))

    def has(self, text: str) -> bool:
        return any(text in line for line in list(self.lines))

    def text(self) -> str:
        return "\n".join(self.lines)


class Witness:
    """A plain Zenoh client noting every sequence number each object puts on the bus, and asking the room."""

    def __init__(self, endpoint: str) -> None:
        self.seen: dict[str, set[int]] = defaultdict(set)
        self._lock = threading.Lock()
        self.session = zenoh.open(loopback_config("client", connect=[endpoint]))
        self.subscribers = [
            self.session.declare_subscriber(f"{PREFIX}/objects/*/{stream}", self._on_sample)
            for stream in ("pose", "events")
        ]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        message = json.loads(sample.payload.to_bytes())
        with self._lock:
            self.seen[message["object"]].add(int(message["seq"]))

    def seen_now(self) -> dict[str, set[int]]:
        with self._lock:
            return {name: set(seqs) for name, seqs in self.seen.items()}

    def ask(self, selector: str, timeout: float = 10.0) -> dict[str, Any]:
        """Every ok reply to ``selector``, by key."""
        return {
            str(reply.ok.key_expr): json.loads(reply.ok.payload.to_bytes())
            for reply in self.session.get(selector, timeout=timeout)
            if reply.ok is not None
        }

    def live(self, kind: str) -> int:
        return sum(r.ok is not None for r in self.session.liveliness().get(f"{PREFIX}/agents/{kind}/*", timeout=3.0))

    def rings(self) -> dict[str, dict[str, Any]]:
        replies = self.ask(f"{PREFIX}/objects/*/state?since=-1;kind=all", timeout=20.0)
        return {value["object"]: value for value in replies.values()}

    def context(self) -> dict[str, dict[str, Any]]:
        replies = self.ask(f"{PREFIX}/context/objects")
        return {view["id"]: view for views in replies.values() for view in views}

    def close(self) -> None:
        for subscriber in self.subscribers:
            subscriber.undeclare()
        self.session.close()


def stored_seqs(db: Path) -> dict[str, list[int]]:
    """Every object's sequence numbers in the history (poses and its own events), repeats included."""
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30.0)
    try:
        rows = conn.execute(
            "SELECT object, seq FROM poses UNION ALL SELECT object, seq FROM events WHERE stream = 'object'"
        ).fetchall()
    finally:
        conn.close()
    found: dict[str, list[int]] = defaultdict(list)
    for name, seq in rows:
        found[name].append(seq)
    return found


def started_pids(up: Output) -> dict[str, int]:
    pids = {}
    for line in list(up.lines):
        if line.startswith("[up] started "):
            name, _, rest = line.removeprefix("[up] started ").partition(" (pid ")
            pids[name] = int(rest.rstrip(")"))
    return pids


def context_lag(witness: Witness) -> list[str]:
    """Objects missing from the context, lost there, or with a pose older than their own agent's a moment before."""
    rings = witness.rings()
    views = witness.context()
    behind = []
    for name in OBJECTS:
        ring_pose = (rings.get(name) or {}).get("pose")
        view = views.get(name)
        if ring_pose is None or view is None or not view.get("alive") or view.get("pose") is None:
            behind.append(f"{name}: ring pose {ring_pose and ring_pose['seq']}, context view {view}")
        elif view["pose"]["seq"] < ring_pose["seq"]:
            behind.append(f"{name}: ring pose {ring_pose['seq']}, context pose {view['pose']['seq']}")
    return behind


def wait_for_current_context(witness: Witness, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while behind := context_lag(witness):
        assert time.monotonic() < deadline, "the context is not complete and current: " + "; ".join(behind)
        time.sleep(0.2)


@pytest.mark.slow
@pytest.mark.soak
def test_twenty_objects_through_kill_9_of_the_stores_and_a_router_restart(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    folder = write_deployment(tmp_path / "room", soak_room(endpoint))
    kqml_port = free_port()
    db = tmp_path / "history.sqlite3"
    router_log = tmp_path / "router.log"

    def start_router() -> subprocess.Popen[bytes]:
        router = start_logged(router_log, "router", "-d", str(folder), "--listen", endpoint)
        runs = router_log.read_text().count("roomsense router") if router_log.exists() else 0
        wait_for(lambda: router_log.read_text().count("roomsense router") > runs, timeout=30.0, what="the router")
        return router

    router = start_router()
    command = [sys.executable, "-m", "roomsense.agents", "up", str(folder), "--connect", endpoint, "--quiet"]
    command.append("--no-web")
    files = ["--kqml-port", str(kqml_port), "--db", f"sqlite:///{db}", "--log-dir", str(tmp_path / "log")]
    up_process = subprocess.Popen(
        [*command, *files], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    up = Output(up_process.stdout)
    witness = Witness(endpoint)
    subscriber: subprocess.Popen[str] | None = None
    try:
        wait_for(lambda: len(started_pids(up)) == 22, timeout=60.0, what=f"up's children\n{up.text()}")
        wait_for_current_context(witness, timeout=180.0)

        def in_history() -> int:
            return len(witness.ask(f"{PREFIX}/history/objects").get(f"{PREFIX}/history/objects", []))

        wait_for(lambda: in_history() == len(OBJECTS), timeout=60.0, what="every object in the history")
        pids = started_pids(up)
        watched = "(subscribe :content (ask-one :content (pose obj-01 ?x ?y ?h)))"
        subscriber = subprocess.Popen(
            [sys.executable, "-m", "roomsense.agents", "kqml", "--port", str(kqml_port), watched],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        told, said = Output(subscriber.stdout), Output(subscriber.stderr)
        wait_for(lambda: told.has("(pose obj-01 "), timeout=30.0, what="the KQML subscriber's first answer")

        began = time.monotonic()

        def at(share: float) -> None:
            time.sleep(max(0.0, began + share * SOAK_S - time.monotonic()))

        at(0.25)
        os.kill(pids["history"], signal.SIGKILL)
        wait_for(lambda: up.has(f"history (pid {pids['history']}) killed by SIGKILL"), timeout=10.0, what="restart")
        wait_for(lambda: witness.live("history") == 1, timeout=60.0, what="the restarted history store")

        at(0.5)
        router.send_signal(signal.SIGKILL)
        router.wait(10)
        time.sleep(1.0)  # the objects go on publishing into a room without a router
        router = start_router()
        wait_for(lambda: witness.live("object") == 20, timeout=60.0, what="the objects back on the router")
        wait_for(lambda: witness.live("history") == 1, timeout=60.0, what="the history store back on the router")

        at(0.75)
        lines_before = len(told.lines)
        os.kill(pids["context"], signal.SIGKILL)
        wait_for(lambda: up.has(f"context (pid {pids['context']}) killed by SIGKILL"), timeout=10.0, what="restart")
        wait_for(lambda: said.has("resubscribed 1 subscription"), timeout=60.0, what=f"KQML back\n{said.text()}")

        at(1.0)
        wait_for_current_context(witness, timeout=30.0)
        assert len(told.lines) > lines_before and subscriber.poll() is None, "the KQML subscription went on"
        rings = witness.rings()
        stats = witness.ask(f"{PREFIX}/history/stats").get(f"{PREFIX}/history/stats")

        up_process.send_signal(signal.SIGINT)
        assert up_process.wait(180) == 0, up.text()
        seen = witness.seen_now()
    finally:
        if subscriber is not None:
            kill_if_running(subscriber)
        witness.close()
        if up_process.poll() is None:
            up_process.kill()
            up_process.wait(30)
        router.send_signal(signal.SIGTERM)
        router.wait(30)
    assert not up.has("killing it (SIGKILL)"), f"every stage stopped within its grace\n{up.text()}"

    stored = stored_seqs(db)
    problems = []
    total = 0
    for name in OBJECTS:
        ring = rings[name]
        published = {m["seq"] for m in ring["messages"]}
        assert len(published) < RING_SIZE, f"{name}: the ring held the whole run"
        assert ring["oldest"] == min(published) and ring["seq"] == max(published)
        last_asked = ring["seq"]
        published |= {seq for seq in seen.get(name, ()) if seq > last_asked}
        rows = stored.get(name, [])
        total += len(rows)
        twice = len(rows) - len(set(rows))
        missing = sorted(published - set(rows))
        unknown = sorted(seq for seq in set(rows) - published if seq <= last_asked)
        if twice or missing or unknown:
            problems.append(
                f"{name}: {len(published)} published, {len(rows)} stored; {twice} stored twice;"
                f" {len(missing)} missing {missing[:20]}; {len(unknown)} never published {unknown[:20]}"
            )
    print(f"soak {SOAK_S:g} s: {total} rows of {len(OBJECTS)} objects stored; history stats {stats}")
    assert not problems, "\n".join([*problems, f"history stats before the stop: {stats}"])
