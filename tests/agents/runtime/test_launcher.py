"""The launcher behind ``roomsense up``: children in their own process group, restarted when they die, stopped."""

from __future__ import annotations

import os
import signal
import time
from functools import partial
from pathlib import Path

from roomsense.agents.runtime.launcher import Launcher, child_main, cli_command, describe_status, log_tail

from ...support.network import free_port
from ...support.rooms import write_deployment, zoned_room
from ...support.waiting import eventually

wait_for = partial(eventually, timeout=20.0, interval=0.05)


def test_a_failing_child_is_restarted_then_given_up_with_its_last_log_lines(tmp_path: Path) -> None:
    exits = []
    said: list[str] = []
    with Launcher(log_dir=tmp_path, max_restarts=1, grace_s=2, say=said.append) as launcher:
        child = launcher.start("broken", ["agent", "object", "--id", "no-such-object"])
        first_pid = child.pid
        assert first_pid is not None and os.getpgid(first_pid) == first_pid, "its own process group"

        def exited_twice() -> bool:
            exits.extend(launcher.check())
            return len(exits) >= 2

        assert wait_for(exited_twice)
        assert child.restarts == 1 and child.pid != first_pid
        time.sleep(0.6)
        assert launcher.check() == [] and not child.running(), "no restart beyond max_restarts"
        assert child.gave_up
    assert [(exit.status, exit.restart_in) for exit in exits] == [(2, 0.5), (2, None)]
    log = (tmp_path / "broken.log").read_text()
    assert log.count("no object 'no-such-object'") == 2
    restarted, gave_up = said
    assert restarted.startswith(f"broken (pid {first_pid}) exited with status 2 after ")
    assert restarted.endswith("; restarting it in 0.5 s (restart 1 of 1)")
    head, *tail = gave_up.splitlines()
    assert head.startswith(f"broken (pid {child.pid}) exited with status 2 after ")
    assert "giving up on it after 1 restart in a row, none of which ran 60 s" in head
    assert tail[0] == f"its last log lines ({tmp_path / 'broken.log'}):"
    assert any("no object 'no-such-object'" in line for line in tail[1:]), gave_up
    assert all(line.startswith("  | ") for line in tail[1:])


def test_the_restart_budget_resets_after_a_child_ran_for_a_while(tmp_path: Path, zenoh_endpoint: str) -> None:
    """Each run lasts longer than ``reset_after_s``: a budget of one restart never runs out (it used to after one)."""
    room = write_deployment(tmp_path / "room", zoned_room("budget").format(endpoint=zenoh_endpoint))
    exits = []
    said: list[str] = []
    args = ["agent", "context", "-d", str(room), "--no-kqml", "--duration", "1.0"]
    with Launcher(log_dir=tmp_path, max_restarts=1, reset_after_s=1.0, say=said.append) as launcher:
        child = launcher.start("context", args)

        def exited_three_times() -> bool:
            exits.extend(launcher.check())
            return len(exits) >= 3

        assert wait_for(exited_three_times, timeout=60.0), said
    assert [(exit.status, exit.restart_in) for exit in exits[:3]] == [(0, 0.5)] * 3
    assert all(text.endswith("; restarting it in 0.5 s (restart 1 of 1)") for text in said[:3]), said
    assert not child.gave_up


def test_a_running_child_stops_cleanly_on_sigterm(tmp_path: Path) -> None:
    launcher = Launcher(log_dir=tmp_path, grace_s=10)
    child = launcher.start("router", ["router", "--listen", f"tcp/127.0.0.1:{free_port()}"])
    assert wait_for(lambda: "roomsense router" in (tmp_path / "router.log").read_text())
    assert child.running()
    launcher.stop_all()
    assert child.process is not None and child.process.returncode == 0, "it ran its own shutdown, no SIGKILL"


def test_stages_stop_in_order_and_a_child_that_ignores_sigterm_is_killed_and_said(tmp_path: Path) -> None:
    said: list[str] = []
    launcher = Launcher(log_dir=tmp_path, grace_s=1.0, say=said.append)
    # The first router is frozen with SIGSTOP: it stands for a child that hangs while it stops.
    stubborn = launcher.start("stubborn", ["router", "--listen", f"tcp/127.0.0.1:{free_port()}"], stage=0)
    later = launcher.start("later", ["router", "--listen", f"tcp/127.0.0.1:{free_port()}"], stage=1)
    for name in ("stubborn", "later"):
        assert wait_for(lambda name=name: "roomsense router" in (tmp_path / f"{name}.log").read_text())
    assert launcher.stages() == [0, 1]
    assert stubborn.pid is not None
    os.kill(stubborn.pid, signal.SIGSTOP)  # it cannot act on SIGTERM; SIGKILL still ends it
    stopped = launcher.stop_stage(0)
    assert stopped == [stubborn] and stubborn.process is not None
    assert stubborn.process.returncode == -signal.SIGKILL
    assert later.running(), "a later stage is still running while an earlier one stops"
    assert said == [
        f"stubborn (pid {stubborn.pid}) did not stop within 1 s of SIGTERM: killing it (SIGKILL); what it had not"
        " finished is lost (see its log; a longer --grace helps)"
    ]
    launcher.stop_all()
    assert later.process is not None and later.process.returncode == 0
    assert launcher.check() == [], "nothing is restarted once stopping began"


def test_exit_statuses_and_log_tails_in_words(tmp_path: Path) -> None:
    assert describe_status(2) == "exited with status 2"
    assert describe_status(-signal.SIGKILL) == "killed by SIGKILL"
    assert describe_status(-200) == "killed by signal 200"
    log = tmp_path / "x.log"
    log.write_text("".join(f"line {n}\n" for n in range(100)))
    assert log_tail(log, 3) == ["line 97", "line 98", "line 99"]
    assert log_tail(tmp_path / "missing.log") == [] and log_tail(None) == []


def test_child_entry_point_checks_its_arguments() -> None:
    assert child_main(["--bogus"]) == 2
    command = cli_command(["up"], parent_pid=42)
    assert command[-4:] == ["--parent", "42", "--", "up"]
