"""Subscribers that never read: dropped at the send limit with their buffers freed at once.

The facilitator runs as ``roomsense kqml --serve`` in a process of its own, so its memory is measured
from ``/proc``; the slow subscribers are processes too, that subscribe and then never read nor close.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from functools import partial
from pathlib import Path
from typing import Any

import pytest

from ..support.network import free_port
from ..support.waiting import eventually

wait_for = partial(eventually, interval=0.05)

SLOW_SUBSCRIBERS = 20
PAYLOAD = "x" * 200_000
"""Every tell changes the one subscribed fact to a 200 kB answer, so each tell sends 200 kB to every subscriber."""


def rss_kib(pid: int, field: str = "VmRSS") -> int:
    """The resident memory of ``pid`` now (``VmHWM``: at its peak so far), in KiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1])
    raise AssertionError(f"no {field} for pid {pid}")


def open_sockets(pid: int) -> int:
    count = 0
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            count += os.readlink(f"/proc/{pid}/fd/{fd}").startswith("socket:")
        except FileNotFoundError:
            continue
    return count


class Facilitator:
    """``roomsense kqml --serve`` with its stderr (the log) collected line by line."""

    def __init__(self, cwd: Path) -> None:
        self.port = free_port()
        self.log: list[str] = []
        command = [sys.executable, "-m", "roomsense.agents", "kqml", "--serve", "--port", str(self.port)]
        self.process = subprocess.Popen(
            [*command, "--fact", '(pose big 0 0 "")'],
            cwd=cwd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert self.process.stdout is not None
        assert self.process.stdout.readline().startswith("KQML facilitator on")
        threading.Thread(target=self._read_log, daemon=True).start()

    def _read_log(self) -> None:
        assert self.process.stderr is not None
        for line in self.process.stderr:
            self.log.append(line.rstrip("\n"))

    def drops(self) -> int:
        return sum("past the 8388608-byte send limit" in line for line in list(self.log))

    def close(self) -> None:
        self.process.terminate()
        self.process.wait(10)
        for stream in (self.process.stdout, self.process.stderr):
            if stream is not None:
                stream.close()


class Teller:
    """A KQML agent that changes the big fact as fast as the facilitator takes it, and reads its answers."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=30)
        self.told = 0

    def tell(self, count: int) -> None:
        for _ in range(count):
            self.told += 1
            self.sock.sendall(f'(tell :content (pose big {self.told} 0 "{PAYLOAD}"))\n'.encode())

    def sync(self) -> None:
        """Ask for the fact and wait for the answer: every tell before it has been handled."""
        self.sock.sendall(b"(ask-one :reply-with sync :content (pose big ?x ?y ?h))\n")
        received = b""
        while f"(pose big {self.told} 0 ".encode() not in received:
            chunk = self.sock.recv(1 << 20)
            assert chunk, "the facilitator closed the teller's connection"
            received += chunk

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def facilitator(tmp_path: Path) -> Iterator[Facilitator]:
    running = Facilitator(tmp_path)
    try:
        yield running
    finally:
        running.close()


def test_slow_subscribers_are_aborted_and_the_facilitator_gives_their_memory_back(
    facilitator: Facilitator, start_peer: Any
) -> None:
    pid = facilitator.process.pid
    teller = Teller(facilitator.port)
    try:
        teller.tell(50)  # the facilitator's own working set for 200 kB messages, before anyone is slow
        teller.sync()
        before_kib, sockets_before = rss_kib(pid), open_sockets(pid)

        subscribers = [
            start_peer("silent_subscriber.py", str(facilitator.port), "(pose big ?x ?y ?h)")
            for _ in range(SLOW_SUBSCRIBERS)
        ]
        for subscriber in subscribers:
            assert subscriber.read() == {"subscribed": True}
        assert wait_for(lambda: open_sockets(pid) == sockets_before + SLOW_SUBSCRIBERS, timeout=20.0)

        def all_dropped() -> bool:
            teller.tell(5)
            teller.sync()
            return facilitator.drops() >= SLOW_SUBSCRIBERS

        assert wait_for(all_dropped, timeout=120.0), facilitator.log[-5:]
        peak_kib = rss_kib(pid, "VmHWM")
        assert all(subscriber.process.poll() is None for subscriber in subscribers), "they never read nor close"

        # Their connections are gone at once, with their unsent bytes: the sockets and the memory.
        closed = wait_for(lambda: open_sockets(pid) == sockets_before, timeout=10.0)
        back = wait_for(lambda: rss_kib(pid) <= before_kib + 5 * 1024, timeout=10.0)
        after_kib = rss_kib(pid)
        memory = f"RSS {before_kib} KiB before, {peak_kib} KiB at its peak, {after_kib} KiB after"
        assert peak_kib > before_kib + SLOW_SUBSCRIBERS * 4 * 1024, f"the unsent bytes did pile up: {memory}"
        assert closed, f"{open_sockets(pid)} sockets open, {sockets_before} before; {memory}"
        assert back, memory
        assert facilitator.drops() == SLOW_SUBSCRIBERS
    finally:
        teller.close()
