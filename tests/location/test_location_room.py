"""Terminals in the whole room: location server -> context agent -> KQML (location ?t ?x ?y), and history."""

from __future__ import annotations

import asyncio
import json
import time
from functools import partial
from pathlib import Path

import msgspec
import pytest
import zenoh

from roomsense.agents.context.agent import ContextAgent
from roomsense.agents.context.kqml_provider import ZenohContextProvider
from roomsense.agents.context.kqml_service import KqmlService
from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backend import open_backend
from roomsense.agents.location.repository import find_terminal
from roomsense.agents.location.server import LocationServer
from roomsense.agents.location.terminal import TerminalAgent
from roomsense.agents.runtime.deployment import load_deployment
from roomsense.agents.session import open_session
from roomsense.kqml.client import KqmlClient
from roomsense.protocol.deployment import Deployment

from ..conftest import free_port
from ..support.waiting import eventually

wait_for = partial(eventually, timeout=10.0, interval=0.05)

DEPLOYMENT = Path(__file__).resolve().parents[2] / "deployments" / "tag-grid"


def deployment_on(endpoint: str) -> Deployment:
    deployment = load_deployment(DEPLOYMENT)
    return msgspec.structs.replace(deployment, zenoh=msgspec.structs.replace(deployment.zenoh, connect=(endpoint,)))


def trajectory(session: zenoh.Session, deployment: Deployment, terminal: str) -> list[list[float]]:
    key = deployment.keys.history("objects", terminal, "trajectory") + "?_time=[now(-1h)..]"
    replies = list(session.get(key, timeout=5))
    ok = [r.ok for r in replies if r.ok is not None]
    return json.loads(ok[0].payload.to_bytes())["rows"] if ok else []


def history_stats(session: zenoh.Session, deployment: Deployment) -> list[bytes]:
    return [r.ok.payload.to_bytes() for r in session.get(deployment.keys.history("stats"), timeout=5) if r.ok]


async def kqml_locations(port: int) -> tuple[object, list[object]]:
    async with KqmlClient("127.0.0.1", port, name="location-test") as client:
        one = await client.ask_one("(location phone-1 ?x ?y)")
        every = await client.ask_all("(location ?t ?x ?y)", aspect="?t")
        return one, every


def test_terminals_reach_kqml_and_history(zenoh_endpoint: str, tmp_path: Path) -> None:
    deployment = deployment_on(zenoh_endpoint)
    backend = open_backend(f"sqlite:///{tmp_path}/history.sqlite3")
    port = free_port()
    with (
        open_session(deployment) as context_session,
        open_session(deployment) as history_session,
        open_session(deployment) as server_session,
        open_session(deployment) as terminal_session,
        open_session(deployment) as app,
    ):
        context = ContextAgent(deployment, context_session)
        provider = ZenohContextProvider(context)
        history = HistoryAgent(deployment, history_session, backend, backfill=False)
        try:
            with (
                KqmlService(provider, host="127.0.0.1", port=port) as service,
                LocationServer(deployment, server_session),
                TerminalAgent(deployment, find_terminal(deployment, "phone-1"), terminal_session) as phone,
                TerminalAgent(deployment, find_terminal(deployment, "tablet"), terminal_session) as tablet,
            ):
                time.sleep(0.3)
                for _ in range(4):
                    phone.scan_once(0.5)
                    tablet.scan_once(0.5)
                assert phone.wait_for_estimates(4)
                last = phone.last_estimate
                assert last is not None and last.seq == 4
                stored = wait_for(lambda: len(trajectory(app, deployment, "phone-1")) == 4)
                assert stored, history_stats(app, deployment)
                one, every = asyncio.run(kqml_locations(service.port))
        finally:
            history.close()
            provider.close()
            context.close()
            backend.close()
    assert one is not None
    assert one[0] == "location" and one[1] == "phone-1"
    assert (float(one[2]), float(one[3])) == pytest.approx((last.x, last.y))
    assert set(every) >= {"phone-1", "tablet"}
