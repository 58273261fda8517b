"""``roomsense up`` says every restart with its reason, and when it gives up on a child, with its last log lines."""

from __future__ import annotations

import os
import re
import signal
from functools import partial
from pathlib import Path

import pytest

from ...support.waiting import eventually
from .test_up import Up

wait_for = partial(eventually, timeout=60.0, interval=0.05)


@pytest.mark.slow
def test_up_says_each_restart_and_gives_up_on_a_child_with_its_last_log_lines(tmp_path: Path) -> None:
    up = Up(tmp_path, "--quiet", "--db", "sqlite:////proc/no-such-dir/history.sqlite3")
    try:
        assert wait_for(lambda: "object-tv" in up.children()), up.output()
        tv = up.children()["object-tv"]
        os.kill(tv, signal.SIGKILL)
        killed = re.compile(rf"^\[up\] object-tv \(pid {tv}\) killed by SIGKILL after [\d.]+ s; restarting it in 0.5 s")
        assert wait_for(lambda: any(killed.match(line) for line in up.lines)), up.output()
        # The history store cannot open its database: five restarts (0.5 s, doubling), then up gives up on it.
        assert wait_for(lambda: up.saw("giving up on it after 5 restarts in a row")), up.output()
        lines = list(up.lines)
        restarts = [line for line in lines if re.match(r"^\[up\] history \(pid \d+\) exited with status 2 after", line)]
        delays = ("0.5", "1", "2", "4", "8")
        assert [line.split("; ", 1)[1] for line in restarts] == [
            *(f"restarting it in {delay} s (restart {n} of 5)" for n, delay in enumerate(delays, 1)),
            "giving up on it after 5 restarts in a row, none of which ran 60 s; fix the cause and run up again",
        ], up.output()
        at = next(i for i, line in enumerate(lines) if "giving up on it" in line)
        assert lines[at + 1] == f"[up] its last log lines ({tmp_path / 'log' / 'history.log'}):"
        error = "[up]   | roomsense: error: cannot open SQLite database /proc/no-such-dir/history.sqlite3: "
        assert lines[at + 2].startswith(error), up.output()
        assert up.process.poll() is None, "the rest of the room runs on"
        up.process.send_signal(signal.SIGINT)
        assert up.process.wait(60) == 0, up.output()
    finally:
        if up.process.poll() is None:
            up.process.kill()
            up.process.wait(10)
