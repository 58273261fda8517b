"""KQML across the building's rooms on the building's own facilitator, over TCP."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

import pytest

from roomsense.kqml.client import KqmlClient
from roomsense.kqml.errors import RemoteError

from .house import House
from .test_agent import placed


def run(coro: Any) -> Any:
    return asyncio.run(asyncio.wait_for(coro, 60.0))


def test_in_room_and_pose_across_rooms_and_a_subscription_through_a_handover(
    house: House, wait: Callable[..., Any]
) -> None:
    agent = house.agent()
    stand, cart = house.carrier("stand", "east"), house.carrier("cart", "east")
    tv = house.carrier("tv", "west")
    stand.pose("east", 100.0, 50.0, 90.0)
    cart.pose("east", 150.0, 50.0)
    tv.pose("west", 300.0, 40.0, None)
    wait(lambda: all(placed(agent, o, r) for o, r in (("stand", "east"), ("cart", "east"), ("tv", "west"))), 20.0)
    server = agent.serve_kqml("127.0.0.1", 0)

    async def session() -> None:
        async with KqmlClient("127.0.0.1", server.port, name="building-app") as kqml:
            assert await kqml.ask_all("(in-room ?o ?r)") == [
                ("in-room", "cart", "east"),
                ("in-room", "stand", "east"),
                ("in-room", "tv", "west"),
            ]
            assert await kqml.ask_if("(in-room tv west)")
            assert not await kqml.ask_if("(in-room tv east)")
            assert await kqml.ask_one("(in-room stand ?r)") == ("in-room", "stand", "east")
            assert await kqml.ask_all("(in-room ?o west)") == [("in-room", "tv", "west")]
            assert await kqml.ask_all("(in-room ?o attic)") == []
            assert sorted(await kqml.ask_all("(pose ?o ?x ?y ?h)")) == [
                ("pose", "cart", 150.0, 50.0, 0.0),
                ("pose", "stand", 100.0, 50.0, 90.0),
                ("pose", "tv", 300.0, 40.0, "nil"),
            ]
            assert await kqml.ask_all("(lost ?o)") == []
            with pytest.raises(RemoteError, match="takes no tells"):
                await kqml.tell("(pose cart 1 2 3)")
            with pytest.raises(RemoteError, match="unknown predicate 'in-zone'"):
                await kqml.ask_all("(in-zone ?o ?z)")

            updates = await kqml.subscribe("(in-room cart ?r)")
            assert await updates.next(timeout=10.0) == ("in-room", "cart", "east")
            cart.enter("west")
            await asyncio.to_thread(cart.pose, "west", 520.0, 60.0)
            assert await updates.next(timeout=20.0) == ("in-room", "cart", "west")
            await updates.cancel()

            lost = await kqml.subscribe("(lost ?o)")
            assert await lost.next(timeout=10.0) is None  # nothing is lost yet
            cart.leave("east")
            cart.leave("west")
            assert await lost.next(timeout=20.0) == ("lost", "cart")
            assert await kqml.ask_all("(lost ?o)") == [("lost", "cart")]
            assert not await kqml.ask_if("(in-room cart ?r)")
            await lost.cancel()

    run(session())
    agent.close()
    assert agent.kqml_server is None and agent.provider is None
