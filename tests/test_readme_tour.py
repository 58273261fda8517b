"""The README's tour, run as a newcomer runs it: every command of its block, in order, each one succeeding.

The commands are taken from README.md as they are written and run from a folder holding copies of
``deployments/`` and ``examples/`` whose router and KQML ports are moved to free ones (so the tour never
meets a room that runs on this machine already); every other word is the README's. Commands that run until
Ctrl-C (``up``, ``watch``, a KQML ``subscribe``, the examples) are started in the background, must show that
they work (a room's events, a first sample, a first answer, a page), and must end cleanly on SIGINT at the
end of the tour, the last one started stopping first.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from .support.network import free_port
from .support.waiting import eventually

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
ENDPOINT = re.compile(r"\b(tcp|tls|udp)/(127\.\d+\.\d+\.\d+):(\d+)")
KQML_PORT = re.compile(r"^(port\s*=\s*)(\d+)", re.MULTILINE)

pytestmark = pytest.mark.slow


def tour_commands() -> list[str]:
    """The commands of the README's "A tour" block, comments and the venv's activation left out."""
    text = (ROOT / "README.md").read_text()
    block = text.split("## A tour", 1)[1].split("```sh", 1)[1].split("```", 1)[0]
    commands = []
    for line in block.splitlines():
        command = line.split("  #", 1)[0].strip()
        if command and not command.startswith(". ") and not command.startswith("source "):
            commands.append(command)
    return commands


def copy_the_rooms(into: Path) -> None:
    """``deployments/`` and ``examples/`` under ``into``, every loopback endpoint and KQML port moved to a free one."""
    shutil.copytree(ROOT / "deployments", into / "deployments", ignore=shutil.ignore_patterns("var"))
    shutil.copytree(ROOT / "examples", into / "examples", ignore=shutil.ignore_patterns("__pycache__"))
    moved: dict[str, int] = {}

    def endpoint(match: re.Match[str]) -> str:
        key = match.group(0)
        moved.setdefault(key, free_port())
        return f"{match.group(1)}/{match.group(2)}:{moved[key]}"

    def kqml_port(match: re.Match[str]) -> str:
        key = f"kqml:{match.group(2)}"
        moved.setdefault(key, free_port())
        return f"{match.group(1)}{moved[key]}"

    for toml in (into / "deployments").rglob("*.toml"):
        text = ENDPOINT.sub(endpoint, toml.read_text())
        toml.write_text(KQML_PORT.sub(kqml_port, text))


@dataclass
class Running:
    """A tour command that runs until Ctrl-C, its output gathered as it comes."""

    command: str
    process: subprocess.Popen[str]
    lines: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line.rstrip("\n"))

    def said(self, pattern: str) -> bool:
        return any(re.search(pattern, line) for line in list(self.lines))

    def output(self) -> str:
        return f"$ {self.command}\n" + "\n".join(self.lines[-40:])


def argv_of(command: str) -> list[str]:
    words = shlex.split(command)
    if words[0] == "roomsense":
        return [str(BIN / "roomsense"), *words[1:]]
    if words[0] == "python":
        return [sys.executable, *words[1:]]
    raise AssertionError(f"the tour runs {words[0]!r}: teach this test how")


def runs_until_stopped(command: str) -> bool:
    words = shlex.split(command)
    return words[0] == "python" or words[1] in ("up", "watch") or (words[1] == "kqml" and "(subscribe" in command)


def works(running: Running) -> bool:
    """Whether a background command shows that it does its job."""
    words = shlex.split(running.command)
    if words[0] == "roomsense" and words[1] == "up":
        return running.said(r"\[up\] logs in") and running.said(r"^\d\d:\d\d:\d\d\.\d{3}  ")  # and a first event
    if "game_board.py" in running.command:
        try:
            with urllib.request.urlopen("http://127.0.0.1:8765/", timeout=2) as page:
                return page.status == 200
        except OSError:
            return False
    return bool(running.lines)


def test_every_command_of_the_tour_runs_in_order(tmp_path: Path) -> None:
    commands = tour_commands()
    assert any(command.startswith("roomsense up") for command in commands), commands
    copy_the_rooms(tmp_path)
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", "PYTHONUNBUFFERED": "1"}
    env.pop("ROOMSENSE_DEPLOYMENT", None)
    background: list[Running] = []
    try:
        for command in commands:
            if runs_until_stopped(command):
                process = subprocess.Popen(
                    argv_of(command),
                    cwd=tmp_path,
                    env=env,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    text=True,
                    start_new_session=True,
                )
                running = Running(command, process)
                background.append(running)
                assert eventually(lambda r=running: works(r) or r.process.poll() is not None, timeout=90.0), (
                    running.output()
                )
                assert running.process.poll() is None and works(running), running.output()
            else:
                done = subprocess.run(
                    argv_of(command), cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120
                )
                assert done.returncode == 0, f"$ {command}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
                assert done.stdout.strip(), f"$ {command} printed nothing\n{done.stderr[-2000:]}"
    finally:
        failures = []
        for running in reversed(background):
            if running.process.poll() is None:
                running.process.send_signal(signal.SIGINT)
            try:
                status = running.process.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(running.process.pid, signal.SIGKILL)
                status = running.process.wait(10)
            if status not in (0, 130) or running.said("Traceback"):  # 130: the shell's code for "ended by Ctrl-C"
                failures.append(f"exit {status}\n{running.output()}")
    assert not failures, "\n\n".join(failures)
