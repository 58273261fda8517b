"""``roomsense up``: the whole room in one command, and nothing left behind when it stops (or is killed)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
from functools import partial
from pathlib import Path

import pytest

from ...support.network import free_port
from ...support.waiting import eventually

wait_for = partial(eventually, timeout=20.0, interval=0.05)

ROOT = Path(__file__).resolve().parents[3]
DEPLOYMENT = ROOT / "deployments" / "smart-room"
STARTED = re.compile(r"^\[up\] started (\S+) \(pid (\d+)\)")


def alive(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie waiting for its reaper counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rpartition(")")[2].split()[0] not in ("Z", "X")


class Up:
    """A running ``roomsense up`` whose output is collected line by line."""

    def __init__(self, tmp_path: Path, *extra: str, web: bool = False) -> None:
        self.lines: list[str] = []
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        ports = ["--listen", self.endpoint, "--kqml-port", str(free_port())]
        ports += ["--web-port", "0"] if web else ["--no-web"]  # the page on a free port, or none
        files = ["--db", f"sqlite:///{tmp_path}/history.sqlite3", "--log-dir", str(tmp_path / "log")]
        self.process = subprocess.Popen(
            [sys.executable, "-m", "roomsense.agents", "up", str(DEPLOYMENT), *ports, *files, *extra],
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line.rstrip("\n"))

    def children(self) -> dict[str, int]:
        found = {}
        for line in list(self.lines):
            match = STARTED.match(line)
            if match:
                found[match.group(1)] = int(match.group(2))
        return found

    def saw(self, text: str) -> bool:
        return any(text in line for line in list(self.lines))

    def output(self) -> str:
        return "\n".join(self.lines)


def query(up: Up, *words: str) -> list[dict]:
    """``roomsense query …`` against the running room: one JSON document per line."""
    command = [sys.executable, "-m", "roomsense.agents", "query", *words, "--compact"]
    done = subprocess.run(
        [*command, "--deployment", str(DEPLOYMENT), "--connect", up.endpoint],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == 0, done.stderr
    return [json.loads(line) for line in done.stdout.splitlines()]


def test_up_runs_the_room_prints_events_and_leaves_nothing_behind(tmp_path: Path) -> None:
    up = Up(tmp_path, "--duration", "8", web=True)
    assert wait_for(lambda: up.saw("object-appeared")), up.output()
    [state] = query(up, "object", "stand")
    assert state["key"] == "lab/smart-room/objects/stand/state" and state["value"]["pose"]["object"] == "stand"
    [zones] = query(up, "context", "zones")
    assert zones["key"] == "lab/smart-room/context/zones" and "sunlit" in zones["value"]
    assert up.process.wait(60) == 0, up.output()
    up.reader.join(5)
    children = up.children()
    agents = {"context", "history", "object-stand", "object-tv", "object-board-1", "object-board-2", "web"}
    assert agents <= set(children)
    assert up.saw("[up] the live map and time travel: http://127.0.0.1:"), up.output()
    assert up.saw("object-appeared"), up.output()
    assert up.saw("zone-entered") or up.saw("facing-began"), "context events from the context agent"
    event_line = next(line for line in up.lines if "object-appeared" in line)
    assert re.match(r"^\d\d:\d\d:\d\d\.\d{3}  \S+\s+object-appeared\s+x=", event_line), event_line
    assert up.lines[-1] == "[up] stopped"
    assert not [name for name, pid in children.items() if alive(pid)]
    assert (tmp_path / "history.sqlite3").exists()
    assert (tmp_path / "log" / "object-stand.log").exists()


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGKILL], ids=["sigterm", "sigkill"])
def test_no_child_outlives_up(tmp_path: Path, signum: int) -> None:
    up = Up(tmp_path)
    try:
        assert wait_for(lambda: len(up.children()) >= 6 and up.saw("object-appeared")), up.output()
        children = up.children()
        assert all(alive(pid) for pid in children.values())
        os.kill(up.process.pid, signum)
        status = up.process.wait(30)
        assert wait_for(lambda: not any(alive(pid) for pid in children.values()), timeout=20), {
            name: pid for name, pid in children.items() if alive(pid)
        }
        if signum == signal.SIGTERM:
            assert status == 0, up.output()
            up.reader.join(5)
            assert up.lines[-1] == "[up] stopped"
    finally:
        if up.process.poll() is None:
            up.process.kill()
            up.process.wait(10)


def test_the_logs_go_to_the_deployments_own_var_whatever_folder_up_runs_in(tmp_path: Path) -> None:
    # Two rooms started from one folder must not write one var/log/context.log.
    copy = tmp_path / "rooms" / "smart-room"
    shutil.copytree(DEPLOYMENT, copy, ignore=shutil.ignore_patterns("var"))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    ports = ["--listen", f"tcp/127.0.0.1:{free_port()}", "--kqml-port", str(free_port()), "--no-web"]
    done = subprocess.run(
        [sys.executable, "-m", "roomsense.agents", "up", str(copy), *ports, "--duration", "3", "--quiet"],
        cwd=elsewhere,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"[up] logs in {copy / 'var' / 'log'}/" in done.stdout
    assert (copy / "var" / "log" / "context.log").exists() and (copy / "var" / "history.sqlite3").exists()
    assert not (elsewhere / "var").exists()
