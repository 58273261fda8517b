"""``roomsense up`` stops the room in order: the last sample every object published is in the history."""

from __future__ import annotations

import json
import signal
import sqlite3
import threading
from collections import defaultdict
from functools import partial
from pathlib import Path

import zenoh

from roomsense.agents.cli.up import Stage, child_commands
from roomsense.agents.runtime import load_deployment

from ...support.network import loopback_config
from ...support.waiting import eventually
from .test_up import ROOT, Up, alive

wait_for = partial(eventually, timeout=30.0, interval=0.05)

OBJECTS = ("stand", "tv", "board-1", "board-2")


class OrderedUp(Up):
    """``up`` whose output is read with, at each ``[up] stopping …`` line, the children still alive then."""

    def __init__(self, tmp_path: Path, *extra: str) -> None:
        self.alive_at: dict[str, set[str]] = {}
        super().__init__(tmp_path, *extra)

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            line = line.rstrip("\n")
            if line.startswith("[up] stopping "):
                self.alive_at[line] = {name for name, pid in self.children().items() if alive(pid)}
            self.lines.append(line)


class Witness:
    """A plain Zenoh client on ``up``'s router that notes every sequence number each object puts on the bus."""

    def __init__(self, endpoint: str) -> None:
        self.seen: dict[str, set[int]] = defaultdict(set)
        self._lock = threading.Lock()
        self.session = zenoh.open(loopback_config("client", connect=[endpoint]))
        self.subscribers = [
            self.session.declare_subscriber(f"lab/smart-room/objects/*/{stream}", self._on_sample)
            for stream in ("pose", "events")
        ]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        message = json.loads(sample.payload.to_bytes())
        with self._lock:
            self.seen[message["object"]].add(int(message["seq"]))

    def snapshot(self) -> dict[str, set[int]]:
        with self._lock:
            return {name: set(seqs) for name, seqs in self.seen.items()}

    def close(self) -> None:
        for subscriber in self.subscribers:
            subscriber.undeclare()
        self.session.close()


def stored_seqs(db: Path) -> dict[str, list[int]]:
    """Every object's sequence numbers in the history database (poses and object events), with repeats."""
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10.0)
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


def test_ctrl_c_stops_objects_first_and_the_history_keeps_their_last_samples(tmp_path: Path) -> None:
    up = OrderedUp(tmp_path, "--quiet")
    witness: Witness | None = None
    try:
        assert wait_for(lambda: set(up.children()) >= {"context", "history", *(f"object-{o}" for o in OBJECTS)})
        witness = Witness(up.endpoint)
        assert wait_for(lambda: all(len(witness.snapshot().get(o, ())) >= 20 for o in OBJECTS)), up.output()
        children = up.children()
        up.process.send_signal(signal.SIGINT)
        assert up.process.wait(60) == 0, up.output()
        up.reader.join(5)
        seen = witness.snapshot()
    finally:
        if witness is not None:
            witness.close()
        if up.process.poll() is None:
            up.process.kill()
            up.process.wait(10)
    assert not [name for name, pid in children.items() if alive(pid)]
    stored = stored_seqs(tmp_path / "history.sqlite3")
    for name in OBJECTS:
        assert len(stored[name]) == len(set(stored[name])), f"{name}: a sequence number stored twice"
        missing = sorted(seen[name] - set(stored[name]))
        assert not missing, f"{name}: published {len(seen[name])}, {len(missing)} not stored: {missing[-10:]}"
        assert max(stored[name]) == max(seen[name]), f"{name}: its last sample is in the history"
    stages = {line.split(":")[0]: names for line, names in up.alive_at.items()}
    objects = {f"object-{o}" for o in OBJECTS}
    assert list(stages) == [
        "[up] stopping the object agents and terminals",
        "[up] stopping the context agent",
        "[up] stopping the history store (it commits what it received before it exits)",
        "[up] stopping the router",
    ], up.output()
    assert stages["[up] stopping the object agents and terminals"] >= {"context", "history", *objects}
    assert stages["[up] stopping the context agent"] == {"context", "history"}, "the objects have exited"
    assert stages["[up] stopping the history store (it commits what it received before it exits)"] == {"history"}
    assert stages["[up] stopping the router"] == set()


def test_every_child_stops_in_its_stage() -> None:
    """Producers first; floors and the location server next; then the context agent; the history store last."""
    stages = {}
    for name in ("smart-room", "e-playground", "tag-grid"):
        folder = ROOT / "deployments" / name
        for command in child_commands(load_deployment(folder), str(folder), [], kqml_port=None, db=None, verbose=0):
            stages[command.name] = command.stage
    assert stages["object-stand"] == stages["terminals"] == Stage.PRODUCERS
    assert stages["location"] == Stage.SERVERS
    assert [name for name, stage in stages.items() if name.startswith("floor-")]
    assert all(stage == Stage.SERVERS for name, stage in stages.items() if name.startswith("floor-"))
    assert stages["context"] == Stage.CONTEXT and stages["history"] == Stage.HISTORY
    assert Stage.PRODUCERS < Stage.SERVERS < Stage.CONTEXT < Stage.HISTORY
