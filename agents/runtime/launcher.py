"""Process supervision for ``roomsense up``: child agents that never outlive their parent.

Each child runs in its own session and process group (a Ctrl-C in the
terminal reaches only ``up``, which then stops the children in order). A child
is started through this module's ``child`` entry point, which asks the Linux
kernel to send it SIGTERM when its parent dies (``PR_SET_PDEATHSIG``, kept
across ``exec``) and then becomes the ``roomsense`` CLI; where that call does
not exist, the entry point runs the CLI in-process with a thread that notices
the parent is gone. So even ``kill -9`` of ``up`` leaves no orphans.

Stopping sends SIGTERM to every child's process group, waits up to
``grace_s`` and then sends SIGKILL to whatever is left.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from .errors import LauncherError

log = logging.getLogger(__name__)

PR_SET_PDEATHSIG = 1


def cli_command(args: Sequence[str], *, parent_pid: int | None = None) -> list[str]:
    """The argv running ``roomsense <args>`` with this interpreter, guarded by a parent-death check."""
    parent = os.getpid() if parent_pid is None else parent_pid
    return [sys.executable, "-m", "roomsense.agents.runtime.launcher", "--parent", str(parent), "--", *args]


@dataclass
class Child:
    """A supervised child agent."""

    name: str
    args: tuple[str, ...]
    log_path: Path | None = None
    process: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    next_start: float = 0.0
    started_at: float = 0.0
    _log_file: IO[bytes] | None = field(default=None, repr=False)

    last_pid: int | None = None

    @property
    def pid(self) -> int | None:
        return self.process.pid if self.process is not None else self.last_pid

    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None


class Launcher:
    """Starts, watches, restarts and stops child agents."""

    def __init__(
        self,
        *,
        grace_s: float = 5.0,
        log_dir: str | Path | None = None,
        restart: bool = True,
        max_restarts: int = 5,
        env: dict[str, str] | None = None,
    ) -> None:
        self.grace_s = grace_s
        self.log_dir = Path(log_dir) if log_dir else None
        self.restart = restart
        self.max_restarts = max_restarts
        self.env = env
        self.children: list[Child] = []
        self._lock = threading.Lock()
        self._stopping = False

    def start(self, name: str, args: Sequence[str]) -> Child:
        """Start ``roomsense <args>`` as child ``name``; output goes to ``<log_dir>/<name>.log`` (or nowhere)."""
        child = Child(name=name, args=tuple(args))
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            child.log_path = self.log_dir / f"{name}.log"
        with self._lock:
            self._spawn(child)
            self.children.append(child)
        return child

    def _spawn(self, child: Child) -> None:
        if child.log_path is not None:
            if child._log_file is None:
                child._log_file = child.log_path.open("ab")
            output: Any = child._log_file
        else:
            output = subprocess.DEVNULL
        env = dict(os.environ if self.env is None else self.env)
        env.setdefault("PYTHONUNBUFFERED", "1")
        try:
            child.process = subprocess.Popen(
                cli_command(child.args),
                stdin=subprocess.DEVNULL,
                stdout=output,
                stderr=output,
                start_new_session=True,
                env=env,
            )
        except OSError as exc:
            raise LauncherError(f"cannot start {child.name}: {exc}") from exc
        child.started_at = time.monotonic()
        child.last_pid = child.process.pid
        log.info("started %s (pid %d): roomsense %s", child.name, child.process.pid, " ".join(child.args))

    def check(self) -> list[tuple[Child, int]]:
        """Reap exited children and restart them with backoff if allowed; returns ``(child, status)`` per exit."""
        exited: list[tuple[Child, int]] = []
        now = time.monotonic()
        with self._lock:
            if self._stopping:
                return exited
            for child in self.children:
                process = child.process
                if process is not None and process.poll() is not None:
                    exited.append((child, process.returncode))
                    child.process = None
                    if self.restart and child.restarts < self.max_restarts:
                        child.restarts += 1
                        child.next_start = now + min(0.5 * 2 ** (child.restarts - 1), 10.0)
                    else:
                        child.next_start = float("inf")
                if child.process is None and child.next_start <= now:
                    try:
                        self._spawn(child)
                    except LauncherError as exc:
                        log.error("%s", exc)
                        child.next_start = float("inf")
        return exited

    def stop_all(self) -> None:
        """SIGTERM every child's process group (last started first), SIGKILL after the grace period."""
        with self._lock:
            self._stopping = True
            children = list(reversed(self.children))
        for child in children:
            _signal_group(child, signal.SIGTERM)
        deadline = time.monotonic() + self.grace_s
        for child in children:
            process = child.process
            if process is None:
                continue
            try:
                process.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s (pid %d) ignored SIGTERM for %.1fs: killing it", child.name, process.pid, self.grace_s)
                _signal_group(child, signal.SIGKILL)
                process.wait()
        for child in children:
            _signal_group(child, signal.SIGKILL)  # helpers a child may have left in its group
            if child._log_file is not None:
                child._log_file.close()
                child._log_file = None

    def __enter__(self) -> Launcher:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop_all()


def _signal_group(child: Child, signum: int) -> None:
    process = child.process
    if process is None:
        return
    try:
        os.killpg(process.pid, signum)
    except (ProcessLookupError, PermissionError):
        return


# ---------------------------------------------------------------- the child side


def _set_parent_death_signal(signum: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, signum, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _cli(args: Sequence[str]) -> list[str]:
    return [sys.executable, "-m", "roomsense.agents", *args]


def child_main(argv: Sequence[str]) -> int:
    """``python -m roomsense.agents.runtime.launcher --parent PID -- <roomsense args>``."""
    argv = list(argv)
    if len(argv) < 3 or argv[0] != "--parent" or argv[2] != "--":
        print("usage: python -m roomsense.agents.runtime.launcher --parent PID -- ARGS...", file=sys.stderr)
        return 2
    parent = int(argv[1])
    args = argv[3:]
    if _set_parent_death_signal(signal.SIGTERM):
        if os.getppid() != parent:  # the parent died before the kernel was told to watch it
            return 1
        os.execv(sys.executable, _cli(args))
    if os.getppid() != parent:
        return 1
    return _supervise_cli(parent, args)


def _supervise_cli(parent: int, args: Sequence[str], interval_s: float = 0.5) -> int:
    """Without a parent-death signal: run the CLI as a child, pass SIGTERM on, stop it when the parent is gone."""
    cli = subprocess.Popen(_cli(args))
    signal.signal(signal.SIGTERM, lambda _signum, _frame: cli.terminate())
    while True:
        try:
            return cli.wait(interval_s)
        except subprocess.TimeoutExpired:
            if os.getppid() != parent:
                cli.terminate()


if __name__ == "__main__":
    sys.exit(child_main(sys.argv[1:]))
