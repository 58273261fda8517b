"""The context bridge through a real facilitator: asks, subscriptions, tells, and provider failures."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Collection
from functools import partial
from typing import Any

import pytest

from roomsense.kqml.client import KqmlClient
from roomsense.kqml.errors import RemoteError, UnknownPredicate
from roomsense.kqml.memory import MemoryProvider
from roomsense.kqml.message import Performative
from roomsense.kqml.provider import ContextProvider

from ..support import waiting

eventually = partial(waiting.eventually, timeout=5.0, interval=0.01)


def run(coro: Any) -> Any:
    return asyncio.run(asyncio.wait_for(coro, 30))


class Distances:
    """A provider whose (near ?a ?b ?cm) reads a bound distance as "within", like the room's context does."""

    def __init__(self) -> None:
        self.pairs = [("stand", "chair", 85.3), ("stand", "lamp", 20.0)]
        self.broken = False

    async def facts(self, predicate: str, args: tuple[Any | None, ...]) -> list[tuple[Any, ...]]:
        if self.broken:
            raise RuntimeError("sensor bus unplugged")
        if predicate == "reading":
            return [("stand", math.nan)]
        if predicate != "near":
            raise UnknownPredicate(predicate, ("near", "reading"))
        a, b, cm = args
        return [
            pair
            for pair in self.pairs
            if (a is None or pair[0] == a) and (b is None or pair[1] == b) and (cm is None or pair[2] <= cm)
        ]

    def predicates(self) -> Collection[str]:
        return ("near", "reading")

    async def tell(self, fact: tuple[Any, ...], *, sender: str) -> None:
        raise UnknownPredicate(fact[0], ("near",))

    async def untell(self, fact: tuple[Any, ...], *, sender: str) -> None:
        raise UnknownPredicate(fact[0], ("near",))

    def watch(self, callback: Any) -> Any:
        return lambda: None


def test_memory_provider_satisfies_the_protocol() -> None:
    assert isinstance(MemoryProvider(), ContextProvider)
    assert isinstance(Distances(), ContextProvider)


def test_asks_answer_bound_patterns_sorry_and_aspects(facilitator) -> None:
    async def scenario() -> None:
        async with KqmlClient("127.0.0.1", facilitator.port, name="asker") as kqml:
            assert await kqml.ask_one("(pose ?who 42.75 ?y ?h)") == ("pose", "stand", 42.75, 35.6, 90.0)
            assert await kqml.ask_all("(pose ?o ?x ?y ?h)", aspect="?o") == ["stand", "chair"]
            assert await kqml.ask_all("(pose nobody ?x ?y ?h)") == []
            assert await kqml.ask_if("(near stand chair ?d)") is True
            assert [a async for a in kqml.stream_all("(pose ?o ?x ?y ?h)")] == [
                ("pose", "stand", 42.75, 35.6, 90.0),
                ("pose", "chair", 120.0, 80.5, 180.0),
            ]
            assert [a async for a in kqml.stream_all("(pose nobody ?x ?y ?h)")] == []
            with pytest.raises(RemoteError, match="unknown predicate"):
                await kqml.ask_one("(levitating ?o)")
            with pytest.raises(RemoteError, match="must be ground"):
                await kqml.tell("(pose ?o 1 2 3)")
            await kqml.untell("(in-zone stand desk)")
            assert await kqml.ask_one("(in-zone stand ?z)") is None
            with pytest.raises(RemoteError, match="no such fact"):
                await kqml.untell("(in-zone stand desk)")

    run(scenario())


def test_subscriptions_update_on_change_share_evaluation_and_discard(facilitator) -> None:
    async def scenario() -> None:
        async with (
            KqmlClient("127.0.0.1", facilitator.port, name="watcher-1") as one,
            KqmlClient("127.0.0.1", facilitator.port, name="watcher-2") as two,
        ):
            zones = await one.subscribe("(in-zone ?o ?z)", ask="ask-all")
            same = await two.subscribe("(in-zone ?o ?z)", ask="ask-all")
            present = await one.subscribe("(in-zone sofa hall)", ask="ask-if")
            assert await zones.next(5) == (("in-zone", "stand", "desk"),)
            assert await same.next(5) == (("in-zone", "stand", "desk"),)
            assert await present.next(5) is None  # sorry: not there yet
            bridge = facilitator.server.bridge
            assert bridge.subscription_count == 3 and len(bridge._groups) == 2

            facilitator.provider.assert_fact(("in-zone", "sofa", "hall"))
            assert await zones.next(5) == (("in-zone", "stand", "desk"), ("in-zone", "sofa", "hall"))
            assert await same.next(5) == (("in-zone", "stand", "desk"), ("in-zone", "sofa", "hall"))
            assert await present.next(5) == "true"

            await same.cancel()
            await two.tell("(in-zone chair door)")  # a tell from a client reaches the other's subscription
            assert await zones.next(5) == (
                ("in-zone", "stand", "desk"),
                ("in-zone", "sofa", "hall"),
                ("in-zone", "chair", "door"),
            )
            discard = Performative("discard", [(":content", ("ask-if", ":content", ("in-zone", "sofa", "hall")))])
            reply = await one.request(discard)
            assert reply.name == "reply" and reply.get("content") == "discarded"
            assert bridge.subscription_count == 1

    run(scenario())
    bridge = facilitator.server.bridge  # closed connections lose their subscriptions
    assert eventually(lambda: facilitator.on_loop(lambda: bridge.subscription_count) == 0)


def test_subscriptions_per_connection_are_bounded(make_server) -> None:
    running = make_server(MemoryProvider([("x", 1)]), max_subscriptions=3)

    async def scenario() -> None:
        async with KqmlClient("127.0.0.1", running.port, name="greedy") as kqml:
            subscriptions = [await kqml.subscribe(f"(x ?v{i})") for i in range(4)]
            for subscription in subscriptions[:3]:
                assert await subscription.next(5) == ("x", 1)
            with pytest.raises(RemoteError, match="too many subscriptions on this connection"):
                await subscriptions[3].next(5)

    run(scenario())
    assert eventually(lambda: running.on_loop(lambda: running.server.bridge.subscription_count) == 0)


def test_provider_meaning_of_bound_arguments_and_its_failures(make_server) -> None:
    provider = Distances()
    running = make_server(provider)

    async def scenario() -> None:
        async with KqmlClient("127.0.0.1", running.port, name="asker") as kqml:
            assert await kqml.ask_all("(near stand ?b 50)") == [("near", "stand", "lamp", 50)]
            assert await kqml.ask_all("(near stand ?b ?d)") == [
                ("near", "stand", "chair", 85.3),
                ("near", "stand", "lamp", 20.0),
            ]
            assert await kqml.ask_one("(near ?a ?a ?d)") is None  # a repeated variable must bind one value
            with pytest.raises(RemoteError, match="could not be written as KQML"):
                await kqml.ask_one("(reading stand ?v)")
            with pytest.raises(RemoteError, match="unknown predicate 'pose'"):
                await kqml.tell("(pose stand 1 2 3)")
            provider.broken = True
            with pytest.raises(RemoteError, match="provider failed: RuntimeError: sensor bus unplugged"):
                await kqml.ask_one("(near stand ?b ?d)")
            provider.broken = False
            assert await kqml.ask_if("(near stand lamp 25)")

    run(scenario())


def test_history_questions_bind_lists_and_pass_bound_times_to_the_provider(make_server) -> None:
    points = ((1700000000.0, 40.0, 35.0, 90.0), (1700000030.0, 42.75, 35.6, 90.0))
    provider = MemoryProvider(
        [
            ("trajectory", "stand", 1700000000, 1700000060, points),
            ("where-at", "stand", 1700000030, 42.75, 35.6),
        ]
    )
    running = make_server(provider)

    async def scenario() -> None:
        async with KqmlClient("127.0.0.1", running.port, name="historian") as kqml:
            answer = await kqml.ask_one("(trajectory stand 1700000000 1700000060 ?points)")
            assert answer == ("trajectory", "stand", 1700000000, 1700000060, points)
            assert await kqml.ask_one("(where-at stand 1700000030 ?x ?y)") == (
                "where-at",
                "stand",
                1700000030,
                42.75,
                35.6,
            )
            assert await kqml.ask_one("(trajectory stand 1 2 ?points)") is None

    run(scenario())


def test_without_a_provider_the_facilitator_says_so(make_server) -> None:
    running = make_server(None)

    async def scenario() -> None:
        async with KqmlClient("127.0.0.1", running.port, name="asker") as kqml:
            with pytest.raises(RemoteError, match="no context-manager"):
                await kqml.ask_one("(pose ?o ?x ?y ?h)")

    run(scenario())
