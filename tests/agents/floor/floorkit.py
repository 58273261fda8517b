"""Helpers for the floor tests: a small fast floor, its agent run on a thread, processes and collected samples."""

from __future__ import annotations

import signal
import subprocess
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from roomsense.agents.floor.agent import FloorAgent, find_floor
from roomsense.agents.floor.sim import FloorWorld, floor_world
from roomsense.agents.runtime import decode_sample, open_session
from roomsense.agents.runtime.devices import DeviceScope
from roomsense.protocol.deployment import Deployment

from ...support.processes import roomsense_command

AMIRA, OMAR = "0A00B1C2D3", "0A00B1C2D4"

FAST_FLOOR_TOML = """
site = "school"
room = "test"

[zenoh]
mode = "client"
connect = ["{endpoint}"]

[[floors]]
id = "f1"
tiles = 6
columns = 3
baud = 115200
t_reader_ms = 20.0
leave_after_cycles = 3
students_db = "sqlite:///{db}"
sim = {{ seed = 5, error_rate = {error_rate}, pc_overhead_ms = 0.0 }}

[[floors.masters]]
id = "m1"
spec = "sim://"
tiles = [1, 2, 3, 4, 5, 6]
baud = 115200

[[floors.students]]
id = "amira"
name = "Amira"
class = "3A"
tags = ["{amira}"]

[[floors.students]]
id = "omar"
name = "Omar"
class = "3B"
tags = ["{omar}"]
"""
"""A 6-tile floor at 115200 baud with a 20 ms reader: cycles of ~15 ms, by default the paper's 11 % errors."""


def fast_floor_text(endpoint: str, db: str | Path, error_rate: float) -> str:
    return FAST_FLOOR_TOML.format(endpoint=endpoint, db=db, error_rate=error_rate, amira=AMIRA, omar=OMAR)


@contextmanager
def running_floor(deployment: Deployment, world: FloorWorld | None = None, **options: Any) -> Iterator[FloorAgent]:
    """The deployment's first floor agent on a session of its own, its cycle loop on a thread.

    ``world`` seeds the agent's device scope: its simulated masters read that world instead
    of one where the students walk.
    """
    floor = find_floor(deployment)
    scope = DeviceScope()
    if world is not None:
        floor_world(scope, floor, world)
    stop = threading.Event()
    with open_session(deployment) as session, FloorAgent(deployment, floor, scope=scope, **options) as agent:
        agent.start(session)
        loop = threading.Thread(target=agent.run, args=(stop,), name="floor-test-loop", daemon=True)
        loop.start()
        try:
            yield agent
        finally:
            stop.set()
            loop.join(10)


class Collector:
    """A plain Zenoh subscriber callback that decodes samples into a list (keeping keys and encodings)."""

    def __init__(self, kind: Any) -> None:
        self.kind = kind
        self.items: list[Any] = []
        self.keys: list[str] = []
        self.encodings: list[str] = []
        self._lock = threading.Lock()

    def __call__(self, sample: Any) -> None:
        item = decode_sample(sample, self.kind)
        with self._lock:
            self.items.append(item)
            self.keys.append(str(sample.key_expr))
            self.encodings.append(str(sample.encoding))

    def snapshot(self) -> list[Any]:
        with self._lock:
            return list(self.items)


def roomsense_process(*args: str) -> subprocess.Popen[str]:
    """``roomsense ARGS`` as a child process (its own interpreter), stdout piped as text."""
    return subprocess.Popen(
        roomsense_command(*args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def stop_process(process: subprocess.Popen[str], timeout: float = 10.0) -> int:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout)
    return process.returncode
