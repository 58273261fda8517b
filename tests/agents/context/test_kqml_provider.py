"""KQML questions answered from the live context (and the history store over Zenoh), over a real TCP facilitator."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh

from roomsense.agents.context.agent import ContextAgent
from roomsense.agents.context.kqml_provider import ZenohContextProvider
from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends import open_backend
from roomsense.agents.runtime.kqml import serve_kqml
from roomsense.kqml.client import KqmlClient
from roomsense.kqml.errors import RemoteError
from roomsense.protocol.deployment import Deployment


def run(coro: Any) -> Any:
    return asyncio.run(asyncio.wait_for(coro, 30.0))


def test_asks_tells_history_and_subscriptions(
    tmp_path: Path,
    deployment: Deployment,
    sessions: Callable[[], zenoh.Session],
    scripted: Callable[..., Any],
    wait: Any,
) -> None:
    backend = open_backend(f"sqlite:///{tmp_path}/h.sqlite3")
    with (
        ContextAgent(deployment).start(sessions()) as agent,
        HistoryAgent(deployment, backend, backfill=False).start(sessions()) as store,
    ):
        # The router routes to the store once it has its declarations: it has them when it shows its token.
        probe = sessions()
        store_token = deployment.keys.agent("history", "main")
        wait(lambda: list(probe.liveliness().get(store_token, timeout=1)), what="the history store's token")
        a, b = scripted("a"), scripted("b")
        begin = time.time()
        a.place(100.0, 100.0, heading=0.0)
        b.place(150.0, 100.0, heading=None)
        wait(lambda: len(agent.state) == 2 and agent.state.near_pairs(), what="two objects near")
        wait(lambda: backend.pose_at("a", time.time()) is not None, what="a's pose stored")
        middle = time.time()
        server = agent.serve_kqml("127.0.0.1", 0)  # served on the agent's state until the agent stops

        async def session() -> None:
            async with KqmlClient("127.0.0.1", server.port, name="tester") as kqml:
                poses = await kqml.ask_all("(pose ?o ?x ?y ?h)")
                assert sorted(poses) == [("pose", "a", 100.0, 100.0, 0.0), ("pose", "b", 150.0, 100.0, "nil")]
                assert await kqml.ask_if("(in-zone a stage)")
                assert not await kqml.ask_if("(in-zone a audience)")
                assert await kqml.ask_one("(near a ?who ?cm)") == ("near", "a", "b", 50.0)
                assert await kqml.ask_all("(near a ?who 10)") == []
                assert await kqml.ask_all("(near ?x b 60)") == [("near", "a", "b", 60)]
                wait(lambda: agent.state.facing_pairs(), what="facing")
                assert await kqml.ask_one("(facing a ?t)") == ("facing", "a", "b")
                where = await kqml.ask_one(f"(where-at a {middle} ?x ?y)")
                assert where == ("where-at", "a", middle, 100.0, 100.0)
                path = await kqml.ask_one(f"(trajectory a {begin - 1} {time.time() + 1} ?points)")
                assert [(x, y) for _, x, y, _ in path[4]] == [(100.0, 100.0)]
                with pytest.raises(RemoteError, match="derived from poses"):
                    await kqml.tell("(in-zone a audience)")

                updates = await kqml.subscribe("(in-zone easel ?zone)")
                assert await updates.next(timeout=10.0) is None  # the easel is nowhere yet
                await kqml.tell("(pose easel 500 100 45 3)")  # its reporter (registered as tester) tells its pose
                assert await updates.next(timeout=10.0) == ("in-zone", "easel", "audience")
                await updates.cancel()

        run(session())
        wait(lambda: backend.seqs("easel"), what="the told pose stored by the history store")
        told = agent.state.view("easel")["pose"]
        assert (told.x, told.y, told.heading, told.sigma_xy, told.estimator) == (500.0, 100.0, 45.0, 3.0, "kqml")
        assert store.garbage.total == 0 and agent.garbage.total == 0
    assert agent.kqml_server is None and agent.provider is None  # stopped with the agent
    backend.close()


def test_unknown_predicates_and_missing_history(deployment: Deployment, sessions: Callable[[], zenoh.Session]) -> None:
    with ContextAgent(deployment).start(sessions()) as agent:
        provider = ZenohContextProvider(agent, history_timeout_s=0.5)
        server = serve_kqml(provider, deployment, host="127.0.0.1", port=0)
        try:

            async def session() -> None:
                async with KqmlClient("127.0.0.1", server.port, name="tester") as kqml:
                    with pytest.raises(RemoteError, match="unknown predicate 'colour'"):
                        await kqml.ask_one("(colour a ?c)")
                    with pytest.raises(RemoteError, match="no history store answered"):
                        await kqml.ask_one("(where-at a 100 ?x ?y)")
                    with pytest.raises(RemoteError, match="must be a finite number"):
                        await kqml.tell("(pose d here 1 2)")

            run(session())
        finally:
            server.stop()
            provider.close()


def test_the_agent_serves_kqml_after_its_rebuild_until_it_stops(
    deployment: Deployment, sessions: Callable[[], zenoh.Session], scripted: Callable[..., Any], wait: Any
) -> None:
    scripted("a").place(100.0, 100.0, heading=45.0)  # before the agent starts: only the rebuild can know it
    agent = ContextAgent(deployment, kqml_address=("127.0.0.1", 0)).start(sessions())
    assert agent.describe().endswith("KQML on 127.0.0.1:0")
    stop = threading.Event()
    loop = threading.Thread(target=agent.run, args=(stop,))
    loop.start()
    try:
        wait(lambda: agent.kqml_server is not None, what="the facilitator")
        assert agent.kqml_server is not None
        port = agent.kqml_server.port

        async def ask() -> Any:
            async with KqmlClient("127.0.0.1", port, name="tester") as kqml:
                return await kqml.ask_all("(pose ?o ?x ?y ?h)")

        assert run(ask()) == [("pose", "a", 100.0, 100.0, 45.0)]
    finally:
        stop.set()
        loop.join(10.0)
        agent.close()
    assert not loop.is_alive() and agent.kqml_server is None
    with pytest.raises(OSError):
        run(ask())  # the facilitator stopped with the agent
