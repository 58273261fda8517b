"""Process supervision for ``roomsense up``: child agents that never outlive their parent.

Each child runs in its own session and process group (a Ctrl-C in the
terminal reaches only ``up``, which then stops the children in order). A child
is started through this module's ``child`` entry point, which asks the Linux
kernel to send it SIGTERM when its parent dies (``PR_SET_PDEATHSIG``, kept
across ``exec``) and then becomes the ``roomsense`` CLI; where that call does
not exist, the entry point runs the CLI in-process with a thread that notices
the parent is gone. So even ``kill -9`` of ``up`` leaves no orphans.

A child that exits is restarted with a growing delay (0.5 s doubling to 10 s),
at most ``max_restarts`` times in a row; a child that ran for ``reset_after_s``
before it exited has its count reset, so a long-lived child is never given up
for a few failures spread over days. Every restart is said with the exit's
reason, and giving up is said with the child's last log lines.

Stopping goes stage by stage, lowest first (``roomsense up``: objects, then
floors and the location server, then the context agent, then the history
store): SIGTERM to every child's process group of the stage, a wait of up to
``grace_s`` for each of them to exit, SIGKILL (said) for whatever is left, then
the next stage. So a stage's children stop while the later ones still listen.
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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple

from .errors import LauncherError

log = logging.getLogger(__name__)

PR_SET_PDEATHSIG = 1
LOG_TAIL_LINES = 12
"""How many of a child's last log lines are shown when it is given up."""


def cli_command(args: Sequence[str], *, parent_pid: int | None = None) -> list[str]:
    """The argv running ``roomsense <args>`` with this interpreter, guarded by a parent-death check."""
    parent = os.getpid() if parent_pid is None else parent_pid
    return [sys.executable, "-m", "roomsense.agents.runtime.launcher", "--parent", str(parent), "--", *args]


def describe_status(status: int) -> str:
    """A child's exit status in words: ``exited with status 2``, ``killed by SIGKILL``."""
    if status < 0:
        try:
            name = signal.Signals(-status).name
        except ValueError:
            name = f"signal {-status}"
        return f"killed by {name}"
    return f"exited with status {status}"


def log_tail(path: Path | None, lines: int = LOG_TAIL_LINES) -> list[str]:
    """The last ``lines`` lines of a child's log file (none when it has no log or it cannot be read)."""
    if path is None:
        return []
    try:
        with path.open("rb") as file:
            file.seek(0, os.SEEK_END)
            size = file.tell()
            file.seek(max(0, size - 64 * 1024))
            text = file.read().decode(errors="replace")
    except OSError:
        return []
    return text.splitlines()[-lines:]


@dataclass
class Child:
    """A supervised child agent."""

    name: str
    args: tuple[str, ...]
    stage: int = 0
    """Children stop stage by stage, lowest first."""
    log_path: Path | None = None
    process: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    """Restarts in a row (reset when a run lasted ``reset_after_s``)."""
    next_start: float = 0.0
    started_at: float = 0.0
    gave_up: bool = False
    _log_file: IO[bytes] | None = field(default=None, repr=False)

    last_pid: int | None = None

    @property
    def pid(self) -> int | None:
        return self.process.pid if self.process is not None else self.last_pid

    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None


class Exit(NamedTuple):
    """A child that exited, as :meth:`Launcher.check` reports it."""

    child: Child
    status: int
    restart_in: float | None
    """Seconds until it is started again; ``None`` when it is given up (or restarts are off)."""


def _log_say(text: str) -> None:
    log.warning("%s", text)


class Launcher:
    """Starts, watches, restarts and stops child agents; ``say`` tells the operator what it does."""

    def __init__(
        self,
        *,
        grace_s: float = 5.0,
        log_dir: str | Path | None = None,
        restart: bool = True,
        max_restarts: int = 5,
        reset_after_s: float = 60.0,
        env: dict[str, str] | None = None,
        say: Callable[[str], None] = _log_say,
    ) -> None:
        self.grace_s = grace_s
        self.log_dir = Path(log_dir) if log_dir else None
        self.restart = restart
        self.max_restarts = max_restarts
        self.reset_after_s = reset_after_s
        self.env = env
        self.say = say
        self.children: list[Child] = []
        self._lock = threading.Lock()
        self._stopping = False
        self._stopped = False

    def start(self, name: str, args: Sequence[str], *, stage: int = 0) -> Child:
        """Start ``roomsense <args>`` as child ``name``; output goes to ``<log_dir>/<name>.log`` (or nowhere)."""
        child = Child(name=name, args=tuple(args), stage=stage)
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
            raise LauncherError(
                f"cannot start {child.name} (roomsense {' '.join(child.args)}): {exc}; "
                "check that this Python can run roomsense"
            ) from exc
        child.started_at = time.monotonic()
        child.last_pid = child.process.pid
        log.info("started %s (pid %d): roomsense %s", child.name, child.process.pid, " ".join(child.args))

    def check(self) -> list[Exit]:
        """Reap exited children, restart them with backoff if allowed (saying so); returns every exit seen."""
        exited: list[Exit] = []
        messages: list[str] = []
        now = time.monotonic()
        with self._lock:
            if self._stopping:
                return exited
            for child in self.children:
                process = child.process
                if process is not None and process.poll() is not None:
                    exited.append(self._exited(child, process, now, messages))
                if child.process is None and child.next_start <= now:
                    try:
                        self._spawn(child)
                    except LauncherError as exc:
                        messages.append(f"giving up on {child.name}: {exc}")
                        child.next_start = float("inf")
                        child.gave_up = True
        for text in messages:
            self.say(text)
        return exited

    def _exited(self, child: Child, process: subprocess.Popen[bytes], now: float, messages: list[str]) -> Exit:
        status = process.returncode
        ran = now - child.started_at
        child.process = None
        what = f"{child.name} (pid {process.pid}) {describe_status(status)} after {ran:.1f} s"
        if ran >= self.reset_after_s:
            child.restarts = 0
        if self.restart and child.restarts < self.max_restarts:
            child.restarts += 1
            delay = min(0.5 * 2 ** (child.restarts - 1), 10.0)
            child.next_start = now + delay
            messages.append(f"{what}; restarting it in {delay:g} s (restart {child.restarts} of {self.max_restarts})")
            return Exit(child, status, delay)
        child.next_start = float("inf")
        child.gave_up = True
        if self.restart:
            why = (
                f"giving up on it after {child.restarts} restart{'' if child.restarts == 1 else 's'} in a row,"
                f" none of which ran "
                f"{self.reset_after_s:g} s; fix the cause and run up again"
            )
        else:
            why = "not restarted (restarts are off)"
        tail = log_tail(child.log_path)
        text = f"{what}; {why}"
        if child.log_path is not None:
            text += f"\nits last log lines ({child.log_path}):" if tail else f"\nits log ({child.log_path}) is empty"
            text += "".join(f"\n  | {line}" for line in tail)
        messages.append(text)
        return Exit(child, status, None)

    def stop_all(self) -> None:
        """Stop the children stage by stage: SIGTERM, up to ``grace_s`` for each stage, SIGKILL (said) for the rest."""
        with self._lock:
            self._stopping = True
            if self._stopped:
                return
            self._stopped = True
            children = list(self.children)
        for stage in self.stages():
            self.stop_stage(stage)
        for child in children:
            _signal_group(child, signal.SIGKILL)  # helpers a child may have left in its group
            if child._log_file is not None:
                child._log_file.close()
                child._log_file = None

    def stages(self) -> list[int]:
        """The stages of the children, in stop order."""
        with self._lock:
            return sorted({child.stage for child in self.children})

    def stop_stage(self, stage: int) -> list[Child]:
        """Stop the children of ``stage`` (no restarts from now on); returns those that were running."""
        with self._lock:
            self._stopping = True
            running = [child for child in self.children if child.stage == stage and child.running()]
        if not running:
            return running
        log.info("stopping %s", ", ".join(child.name for child in running))
        for child in running:
            _signal_group(child, signal.SIGTERM)
        deadline = time.monotonic() + self.grace_s
        for child in running:
            process = child.process
            assert process is not None
            try:
                process.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.say(
                    f"{child.name} (pid {process.pid}) did not stop within {self.grace_s:g} s of SIGTERM: "
                    "killing it (SIGKILL); what it had not finished is lost (see its log; a longer --grace helps)"
                )
                _signal_group(child, signal.SIGKILL)
                process.wait()
            else:
                if process.returncode not in (0, -signal.SIGTERM):
                    self.say(f"{child.name} (pid {process.pid}) {describe_status(process.returncode)} while stopping")
        return running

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
