"""``KqmlClient(reconnect=True)``: a lost facilitator is found again and every subscription goes on by itself."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

from roomsense.kqml.client import KqmlClient
from roomsense.kqml.errors import TransportError
from roomsense.kqml.memory import MemoryProvider

from ..support.network import free_port
from .conftest import RunningServer


def run(coro: Any) -> Any:
    return asyncio.run(asyncio.wait_for(coro, 60))


def poses(x: float) -> MemoryProvider:
    return MemoryProvider([("pose", "stand", x, 35.0, 90.0)], functional={"pose": 1})


async def in_thread(fn: Any) -> Any:
    """Start or stop a facilitator without blocking the client's event loop."""
    return await asyncio.get_running_loop().run_in_executor(None, fn)


def test_a_subscription_survives_a_restart_of_the_facilitator() -> None:
    port = free_port()
    said: list[str] = []
    first = RunningServer(poses(1.0), port=port)
    servers = [first]

    async def scenario() -> None:
        client = KqmlClient("127.0.0.1", port, name="lamp", timeout=1.0, reconnect=True, on_status=said.append)
        async with client:
            updates = await client.subscribe("(pose stand ?x ?y ?h)")
            assert (await updates.next(5))[2] == 1.0
            await in_thread(first.stop)
            with pytest.raises(TransportError, match="still reconnecting after 1 s"):
                await client.ask_one("(pose stand ?x ?y ?h)")  # a send waits for the facilitator, then fails
            assert not client.connected and not client.closed
            second = await in_thread(lambda: RunningServer(poses(2.0), port=port))
            servers.append(second)
            assert (await updates.next(10))[2] == 2.0, "the new facilitator's answer, without asking"
            second.provider.assert_fact(("pose", "stand", 3.0, 35.0, 90.0))
            assert (await updates.next(5))[2] == 3.0, "and its changes"
            assert client.connected and client.reconnects == 1
            assert await client.ask_one("(pose stand ?x ?y ?h)") == ("pose", "stand", 3.0, 35.0, 90.0)
            assert "lamp" in second.on_loop(second.server.facilitator.registered_names), "registered again"
            assert second.on_loop(lambda: second.server.bridge.subscription_count) == 1, "subscribed once"

    try:
        run(scenario())
    finally:
        for server in servers:
            server.stop()
    lost, back = said
    assert lost.startswith(f"connection to the facilitator at 127.0.0.1:{port} lost (")
    assert lost.endswith("); reconnecting for up to 60 s")
    assert back.startswith(f"reconnected to the facilitator at 127.0.0.1:{port} after ")
    assert back.endswith(" s; resubscribed 1 subscription")


def test_the_client_gives_up_when_the_facilitator_stays_away() -> None:
    port = free_port()
    said: list[str] = []
    server = RunningServer(poses(1.0), port=port)

    async def scenario() -> None:
        async with KqmlClient("127.0.0.1", port, reconnect=True, reconnect_timeout=1.0, on_status=said.append) as c:
            updates = await c.subscribe("(pose stand ?x ?y ?h)")
            assert (await updates.next(5))[2] == 1.0
            await in_thread(server.stop)
            with pytest.raises(TransportError, match=r"lost .* and not back within 1 s: cannot connect"):
                await updates.next(10)
            assert c.closed
            with pytest.raises(TransportError, match="not connected"):
                await c.ask_one("(pose stand ?x ?y ?h)")

    try:
        run(scenario())
    finally:
        server.stop()
    assert said[0].endswith("; reconnecting for up to 1 s")
    assert "and not back within 1 s: cannot connect to 127.0.0.1:" in said[-1]


def test_without_reconnect_a_lost_facilitator_ends_subscriptions_with_an_error() -> None:
    """It used to end them as if they were done: a ``roomsense kqml`` subscriber exited 0 with the context agent."""
    port = free_port()
    server = RunningServer(poses(1.0), port=port)

    async def scenario() -> None:
        async with KqmlClient("127.0.0.1", port) as client:
            updates = await client.subscribe("(pose stand ?x ?y ?h)")
            assert (await updates.next(5))[2] == 1.0
            await in_thread(server.stop)
            with pytest.raises(TransportError, match=f"connection to the facilitator at 127.0.0.1:{port} lost"):
                await updates.next(10)
            assert client.closed

    try:
        run(scenario())
    finally:
        server.stop()


def test_closing_the_client_ends_its_subscriptions_quietly(facilitator: RunningServer) -> None:
    async def scenario() -> list[Any]:
        client = KqmlClient("127.0.0.1", facilitator.port, reconnect=True)
        await client.connect()
        updates = await client.subscribe("(pose stand ?x ?y ?h)")
        seen = [await updates.next(5)]
        await client.close()
        seen.extend([answer async for answer in updates])
        return seen

    assert run(scenario()) == [("pose", "stand", 42.75, 35.6, 90.0)]
