"""``roomsense agent context`` as a process: Zenoh queries and KQML on the port given with --kqml."""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec
import pytest

from roomsense.agents.cli import build_parser
from roomsense.agents.cli.agent_context import kqml_address
from roomsense.agents.runtime.errors import UsageError
from roomsense.kqml.client import KqmlClient
from roomsense.kqml.errors import TransportError
from roomsense.protocol.deployment import Deployment

from ...support.network import free_port
from ...support.processes import kill_if_running, start_logged


async def ask_when_up(port: int, pattern: str, timeout: float = 30.0) -> Any:
    deadline = asyncio.get_running_loop().time() + timeout
    while True:
        try:
            async with KqmlClient("127.0.0.1", port, name="cli-test", timeout=2.0) as kqml:
                return await kqml.ask_all(pattern)
        except (TransportError, OSError):
            if asyncio.get_running_loop().time() > deadline:
                raise
            await asyncio.sleep(0.1)


def test_context_agent_process_serves_kqml(tmp_path: Path, deployment_dir: Path, scripted: Callable[..., Any]) -> None:
    scripted("a").place(100.0, 100.0, heading=45.0)
    port = free_port()
    log = tmp_path / "context.log"
    process = start_logged(log, "agent", "context", "-d", str(deployment_dir), "--kqml", f"127.0.0.1:{port}")
    try:
        poses = asyncio.run(ask_when_up(port, "(pose ?o ?x ?y ?h)"))
        assert poses == [("pose", "a", 100.0, 100.0, 45.0)]
        zones = asyncio.run(ask_when_up(port, "(in-zone ?o ?z)"))
        assert zones == [("in-zone", "a", "stage")]
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=15.0) == 0, log.read_text()
        said = log.read_text()
        assert "roomsense context agent main on lab/ctx: queries on lab/ctx/context/**" in said
        assert f"KQML on 127.0.0.1:{port}" in said
    finally:
        kill_if_running(process)


def test_command_line_checks(deployment: Deployment) -> None:
    parser = build_parser()

    def address(*flags: str, of: Deployment = deployment) -> tuple[str, int] | None:
        return kqml_address(parser.parse_args(["agent", "context", *flags]), of)

    assert address("--kqml", "127.0.0.1:6200") == ("127.0.0.1", 6200)
    assert address("--kqml", "[::1]:7000") == ("::1", 7000)
    with pytest.raises(UsageError, match="--kqml '6200' must be HOST:PORT"):
        address("--kqml", "6200")
    assert address() is None  # the test room's [kqml] is disabled
    served = msgspec.structs.replace(deployment, kqml=msgspec.structs.replace(deployment.kqml, enabled=True))
    assert address(of=served) == (served.kqml.host, served.kqml.port)
    assert address("--no-kqml", of=served) is None
    args = parser.parse_args(["agent", "history", "--db", "sqlite:///x.sqlite3", "--no-backfill"])
    assert args.db == "sqlite:///x.sqlite3" and args.no_backfill
    with pytest.raises(SystemExit):
        build_parser().parse_args(["agent", "context", "--kqml", "h:1", "--no-kqml"])
