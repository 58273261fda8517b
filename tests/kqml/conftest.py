"""Fixtures of the KQML tests: a real facilitator on a loopback port, run on its own event-loop thread."""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from roomsense.kqml.memory import MemoryProvider
from roomsense.kqml.server import KqmlServerThread

PEERS = Path(__file__).parent / "peers"


class RunningServer(KqmlServerThread):
    """The facilitator of a test, on its own loop thread, always on a fresh loopback port."""

    def __init__(self, provider: MemoryProvider | None, **config: Any) -> None:
        config.setdefault("port", 0)
        super().__init__(provider, host="127.0.0.1", **config)
        self.provider = provider
        self.start()

    def on_loop(self, fn: Any) -> Any:
        """Call ``fn()`` on the server's loop, so it sees the server's state between two events."""

        async def call() -> Any:
            return fn()

        return self.call(call())


def room_facts() -> MemoryProvider:
    return MemoryProvider(
        [
            ("pose", "stand", 42.75, 35.6, 90.0),
            ("pose", "chair", 120.0, 80.5, 180.0),
            ("in-zone", "stand", "desk"),
            ("near", "stand", "chair", 85.3),
        ],
        functional={"pose": 1},
    )


@pytest.fixture
def facilitator() -> Iterator[RunningServer]:
    running = RunningServer(room_facts())
    try:
        yield running
    finally:
        running.stop()


class Peer:
    """A pykqml program in a subprocess; it prints one JSON object per line on stdout."""

    def __init__(self, script: str, *args: str, cwd: Path) -> None:
        env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
        self.process = subprocess.Popen(
            [sys.executable, "-I", str(PEERS / script), *args],
            cwd=cwd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
        )
        self._buffer = b""

    def read(self, timeout: float = 20.0) -> dict[str, Any]:
        assert self.process.stdout is not None
        fd = self.process.stdout.fileno()
        while b"\n" not in self._buffer:
            ready, _, _ = select.select([fd], [], [], timeout)
            if not ready:
                raise TimeoutError(f"peer said nothing for {timeout} s; stderr: {self.stderr_tail()}")
            chunk = os.read(fd, 65536)
            if not chunk:
                raise EOFError(f"peer exited ({self.process.poll()}); stderr: {self.stderr_tail()}")
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        return json.loads(line)

    def write(self, text: str) -> None:
        assert self.process.stdin is not None
        self.process.stdin.write(text.encode() + b"\n")
        self.process.stdin.flush()

    def stderr_tail(self) -> str:
        if self.process.poll() is None:
            return "(still running)"
        assert self.process.stderr is not None
        return self.process.stderr.read().decode(errors="replace")[-2000:]

    def close(self) -> int:
        if self.process.poll() is None:
            self.process.terminate()
        try:
            return self.process.wait(10)
        finally:
            for stream in (self.process.stdin, self.process.stdout, self.process.stderr):
                if stream is not None:
                    stream.close()


@pytest.fixture
def peer_dir(tmp_path: Path) -> Path:
    """A working directory outside the project, so ``import kqml`` in a peer finds pykqml."""
    return tmp_path


@pytest.fixture
def start_peer(peer_dir: Path) -> Iterator[Any]:
    """Start pykqml peers by script name; every one is stopped at the end of the test."""
    peers: list[Peer] = []

    def start(script: str, *args: str) -> Peer:
        peer = Peer(script, *args, cwd=peer_dir)
        peers.append(peer)
        return peer

    yield start
    for peer in peers:
        peer.close()


@pytest.fixture
def make_server() -> Iterator[Any]:
    """Start extra facilitators with their own provider and settings."""
    servers: list[RunningServer] = []

    def start(provider: MemoryProvider | None = None, **config: Any) -> RunningServer:
        running = RunningServer(provider, **config)
        servers.append(running)
        return running

    yield start
    for running in servers:
        running.stop()
