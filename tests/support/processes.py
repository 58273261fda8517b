"""``roomsense`` commands run as child processes, each with its own interpreter, and their clean-up."""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path


def roomsense_command(*args: str) -> list[str]:
    """The command line of ``roomsense ARGS`` run by this interpreter."""
    return [sys.executable, "-m", "roomsense.agents", *args]


def start_logged(log: Path, *args: str) -> subprocess.Popen[bytes]:
    """``roomsense ARGS`` as a child process whose output goes to the end of ``log``."""
    return subprocess.Popen(roomsense_command(*args), stdout=log.open("ab"), stderr=subprocess.STDOUT)


def start_object_agent(deployment_dir: Path, object_id: str, log: Path, *extra: str) -> subprocess.Popen[bytes]:
    """The object agent of ``object_id`` as a child process, logging to ``log``."""
    return start_logged(log, "agent", "object", "-d", str(deployment_dir), "--id", object_id, *extra)


def kill_if_running(process: subprocess.Popen[bytes]) -> None:
    """SIGKILL ``process`` if it is still running, and reap it."""
    if process.poll() is None:
        process.kill()
        process.wait()


def terminate_all(processes: Iterable[subprocess.Popen[bytes] | None], timeout: float = 10.0) -> None:
    """SIGTERM every running process, then wait for each; one that does not stop within ``timeout`` is killed."""
    running = [p for p in processes if p is not None]
    for process in running:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
    for process in running:
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
