"""Terminals in the whole room: location server -> context agent -> KQML (location ?t ?x ?y), and history.

The context agent (with its KQML facilitator) and the history store run as real processes
(`roomsense agent context`, `roomsense agent history`); the location server and two terminals run here.
"""

from __future__ import annotations

import asyncio
import json
import time
from functools import partial
from pathlib import Path

import pytest
import zenoh

from roomsense.agents.location.repository import find_terminal
from roomsense.agents.location.server import LocationServer
from roomsense.agents.location.terminal import TerminalAgent
from roomsense.agents.runtime import open_session
from roomsense.kqml.client import KqmlClient
from roomsense.protocol.deployment import Deployment

from ...support.network import free_port
from ...support.processes import start_logged, terminate_all
from ...support.waiting import eventually

wait_for = partial(eventually, timeout=10.0, interval=0.05)


def trajectory(session: zenoh.Session, deployment: Deployment, terminal: str) -> list[list[float]]:
    key = deployment.keys.history("objects", terminal, "trajectory") + "?_time=[now(-1h)..]"
    replies = list(session.get(key, timeout=5))
    ok = [r.ok for r in replies if r.ok is not None]
    return json.loads(ok[0].payload.to_bytes())["rows"] if ok else []


def history_stats(session: zenoh.Session, deployment: Deployment) -> list[bytes]:
    return [r.ok.payload.to_bytes() for r in session.get(deployment.keys.history("stats"), timeout=5) if r.ok]


def agents_up(session: zenoh.Session, deployment: Deployment) -> bool:
    replies = session.liveliness().get(deployment.keys.agent("*", "*"), timeout=1)
    kinds = {deployment.keys.parse_agent_key(str(r.ok.key_expr))[0] for r in replies if r.ok is not None}
    return {"history", "context"} <= kinds


async def kqml_locations(port: int) -> tuple[object, list[object]]:
    async with KqmlClient("127.0.0.1", port, name="location-test") as client:
        one = await client.ask_one("(location phone-1 ?x ?y)")
        every = await client.ask_all("(location ?t ?x ?y)", aspect="?t")
        return one, every


def test_terminals_reach_kqml_and_history(
    tag_grid: Deployment, tag_grid_dir: Path, zenoh_endpoint: str, app: zenoh.Session, tmp_path: Path
) -> None:
    port = free_port()
    log = tmp_path / "agents.log"
    room = ["-d", str(tag_grid_dir), "--connect", zenoh_endpoint]
    context = start_logged(log, "agent", "context", *room, "--kqml", f"127.0.0.1:{port}")
    history = start_logged(
        log, "agent", "history", *room, "--db", f"sqlite:///{tmp_path}/history.sqlite3", "--no-backfill"
    )
    try:
        assert eventually(lambda: agents_up(app, tag_grid), timeout=30), log.read_text()
        with (
            open_session(tag_grid) as server_session,
            open_session(tag_grid) as terminal_session,
            LocationServer(tag_grid).start(server_session),
            TerminalAgent(tag_grid, find_terminal(tag_grid, "phone-1")).start(terminal_session) as phone,
            TerminalAgent(tag_grid, find_terminal(tag_grid, "tablet")).start(terminal_session) as tablet,
        ):
            time.sleep(0.3)
            for _ in range(4):
                phone.scan_once(0.5)
                tablet.scan_once(0.5)
            assert phone.wait_for_estimates(4)
            last = phone.last_estimate
            assert last is not None and last.seq == 4
            stored = wait_for(lambda: len(trajectory(app, tag_grid, "phone-1")) == 4)
            assert stored, history_stats(app, tag_grid)
            one, every = asyncio.run(kqml_locations(port))
    finally:
        terminate_all([context, history])
    assert context.returncode == 0 and history.returncode == 0, log.read_text()
    assert one is not None
    assert one[0] == "location" and one[1] == "phone-1"
    assert (float(one[2]), float(one[3])) == pytest.approx((last.x, last.y))
    assert set(every) >= {"phone-1", "tablet"}
