"""The launcher behind ``roomsense up``: children in their own process group, restarted when they die, stopped."""

from __future__ import annotations

import os
import time
from functools import partial
from pathlib import Path

from roomsense.agents.runtime.launcher import Launcher, child_main, cli_command

from ...support.network import free_port
from ...support.waiting import eventually

wait_for = partial(eventually, timeout=20.0, interval=0.05)


def test_a_failing_child_is_restarted_then_given_up(tmp_path: Path) -> None:
    exits: list[int] = []
    with Launcher(log_dir=tmp_path, max_restarts=1, grace_s=2) as launcher:
        child = launcher.start("broken", ["agent", "object", "--id", "no-such-object"])
        first_pid = child.pid
        assert first_pid is not None and os.getpgid(first_pid) == first_pid, "its own process group"

        def exited_twice() -> bool:
            exits.extend(status for _child, status in launcher.check())
            return len(exits) >= 2

        assert wait_for(exited_twice)
        assert child.restarts == 1 and child.pid != first_pid
        time.sleep(0.6)
        assert launcher.check() == [] and not child.running(), "no restart beyond max_restarts"
    assert exits == [2, 2]
    log = (tmp_path / "broken.log").read_text()
    assert log.count("no object 'no-such-object'") == 2


def test_a_running_child_stops_cleanly_on_sigterm(tmp_path: Path) -> None:
    launcher = Launcher(log_dir=tmp_path, grace_s=10)
    child = launcher.start("router", ["router", "--listen", f"tcp/127.0.0.1:{free_port()}"])
    assert wait_for(lambda: "roomsense router" in (tmp_path / "router.log").read_text())
    assert child.running()
    launcher.stop_all()
    assert child.process is not None and child.process.returncode == 0, "it ran its own shutdown, no SIGKILL"


def test_child_entry_point_checks_its_arguments() -> None:
    assert child_main(["--bogus"]) == 2
    command = cli_command(["up"], parent_pid=42)
    assert command[-4:] == ["--parent", "42", "--", "up"]
