"""The facilitator over real sockets: names, routing, matchmaking, slow subscribers, timeouts, authentication."""

from __future__ import annotations

import asyncio
import socket
from typing import Any

import pytest

from roomsense.kqml import auth
from roomsense.kqml.client import KqmlClient
from roomsense.kqml.errors import AuthenticationFailed, KqmlError, RemoteError
from roomsense.kqml.memory import MemoryProvider
from roomsense.kqml.message import Performative
from roomsense.kqml.server import KqmlServer, KqmlServerThread
from roomsense.kqml.syntax import Parser, encode_line, loads

from ..support.waiting import eventually


def run(coro: Any) -> Any:
    return asyncio.run(asyncio.wait_for(coro, 30))


async def read_messages(reader: asyncio.StreamReader, parser: Parser, count: int) -> list[Performative]:
    found: list[Performative] = []
    while len(found) < count:
        data = await reader.read(1 << 16)
        if not data:
            break
        found += [Performative.from_expr(item) for item in parser.feed(data)]
    return found


def test_register_binds_names_and_refuses_duplicates(facilitator) -> None:
    async def scenario() -> None:
        async with KqmlClient("127.0.0.1", facilitator.port, name="lamp") as lamp:
            with pytest.raises(RemoteError, match="already registered"):
                await KqmlClient("127.0.0.1", facilitator.port, name="LAMP").connect()
            with pytest.raises(RemoteError, match="reserved"):
                await KqmlClient("127.0.0.1", facilitator.port, name="context-manager").connect()
            assert "lamp" in facilitator.server.facilitator.registered_names()
            reply = await lamp.request(Performative("unregister", [(":name", "lamp")]), receiver=None)
            assert reply.get("content") == "unregistered"
            assert "lamp" not in facilitator.server.facilitator.registered_names()
        # a bare register (pykqml's) gets no reply at all; the name is bound and used as :receiver
        reader, writer = await asyncio.open_connection("127.0.0.1", facilitator.port)
        writer.write(b"(register :name bare)\n(ask-one :reply-with r1 :content (in-zone stand ?z))\n")
        (answer,) = await read_messages(reader, Parser(), 1)
        assert answer.name == "tell" and answer.get("receiver") == "bare" and answer.get("in-reply-to") == "r1"
        writer.close()

    run(scenario())


def test_forward_broadcast_and_receiver_routing_between_agents(facilitator) -> None:
    async def scenario() -> None:
        async with (
            KqmlClient("127.0.0.1", facilitator.port, name="alice") as alice,
            KqmlClient("127.0.0.1", facilitator.port, name="bob") as bob,
            KqmlClient("127.0.0.1", facilitator.port, name="carol") as carol,
        ):
            asked = asyncio.create_task(alice.ask_one("(mood bob ?m)", receiver="bob"))
            question = await asyncio.wait_for(bob.incoming.get(), 5)
            assert question.get("sender") == "alice" and question.get("content") == ("mood", "bob", "?m")
            await bob.reply_to(question, "tell", "(mood bob happy)")
            assert await asked == ("mood", "bob", "happy")

            note = Performative("tell", [(":content", ("note", "hello"))]).to_expr()
            await alice.send(Performative("forward", [(":to", "carol"), (":content", note)]))
            forwarded = await asyncio.wait_for(carol.incoming.get(), 5)
            assert forwarded.get("content") == ("note", "hello") and forwarded.get("sender") == "alice"

            await carol.send(Performative("broadcast", [(":content", ("tell", ":content", ("alarm", "fire")))]))
            for agent in (alice, bob):
                heard = await asyncio.wait_for(agent.incoming.get(), 5)
                assert heard.get("content") == ("alarm", "fire") and heard.get("sender") == "carol"
            assert carol.incoming.empty()

            with pytest.raises(RemoteError, match="unknown receiver nobody"):
                await alice.ask_one("(x ?y)", receiver="nobody")

    run(scenario())


def test_advertise_recommend_recruit_and_broker(facilitator) -> None:
    async def scenario() -> None:
        async with (
            KqmlClient("127.0.0.1", facilitator.port, name="thermo") as thermo,
            KqmlClient("127.0.0.1", facilitator.port, name="user") as user,
        ):
            advert = ("ask-one", ":content", ("temperature", "?room", "?c"))
            ack = await thermo.request(Performative("advertise", [(":content", advert)]), receiver=None)
            assert ack.get("content") == "advertised"

            async def serve_thermo() -> None:
                while True:
                    question = await thermo.incoming.get()
                    room = question.get("content")[1]
                    await thermo.reply_to(question, "tell", ("temperature", room, 21.5))

            server_task = asyncio.create_task(serve_thermo())
            recommend_all = Performative("recommend-all", [(":content", advert)])
            assert (await user.request(recommend_all, receiver=None)).get("content") == ("thermo",)
            pose_ask = ("ask-one", ":content", ("pose", "?o", "?x", "?y", "?h"))
            pose_rec = await user.request(Performative("recommend-one", [(":content", pose_ask)]), receiver=None)
            assert pose_rec.get("content") == "context-manager"
            none = ("ask-one", ":content", ("unicorns", "?n"))
            assert (
                await user.request(Performative("recommend-one", [(":content", none)]), receiver=None)
            ).name == "sorry"

            inner = ("ask-one", ":content", ("temperature", "kitchen", "?c"))
            recruited = await user.request(Performative("recruit-one", [(":content", inner)]), receiver=None)
            assert recruited.get("sender") == "thermo"
            assert recruited.get("content") == ("temperature", "kitchen", 21.5)
            brokered = await user.request(Performative("broker-one", [(":content", inner)]), receiver=None)
            assert brokered.get("sender") == "facilitator"
            assert brokered.get("content") == ("temperature", "kitchen", 21.5)
            via_bridge = ("ask-one", ":content", ("in-zone", "stand", "?z"))
            brokered = await user.request(Performative("broker-one", [(":content", via_bridge)]), receiver=None)
            assert brokered.get("sender") == "facilitator" and brokered.get("content") == ("in-zone", "stand", "desk")
            server_task.cancel()

    run(scenario())


def test_a_slow_subscriber_is_reset_and_the_others_keep_their_updates(make_server) -> None:
    provider = MemoryProvider([("blob", "a", 0, "")], functional={"blob": 1})
    running = make_server(provider, send_buffer_limit=256 * 1024)
    payload = "x" * 20000  # 400 updates of 20 kB overflow the kernel's socket buffers and then the 256 kB limit

    async def scenario() -> tuple[BaseException | None, Any]:
        slow = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        slow.connect(("127.0.0.1", running.port))
        slow.sendall(b"(subscribe :reply-with slow :content (ask-one :content (blob a ?n ?text)))\n")
        async with KqmlClient("127.0.0.1", running.port, name="fast") as fast:
            updates = await fast.subscribe("(blob a ?n ?text)")
            assert (await updates.next(5))[2] == 0
            last = None
            for n in range(1, 400):
                provider.assert_fact(("blob", "a", n, payload))
                last = await updates.next(5)  # the fast subscriber keeps up with every change
                assert last[2] == n
            assert running.server.stats.dropped_slow == 1
        slow.settimeout(5)
        ended: BaseException | None = None
        try:
            while slow.recv(1 << 16):
                continue
        except ConnectionResetError as exc:
            ended = exc
        slow.close()
        return ended, last

    ended, last = run(scenario())
    assert isinstance(ended, ConnectionResetError), "the slow subscriber's connection was reset, its backlog freed"
    assert eventually(lambda: running.on_loop(lambda: running.server.stats.open_connections) == 0)
    assert last[2] == 399


def test_idle_and_partial_timeouts(make_server) -> None:
    running = make_server(MemoryProvider([("x", 1)]), idle_timeout=0.2, partial_timeout=0.1)

    async def scenario() -> None:
        reader, writer = await asyncio.open_connection("127.0.0.1", running.port)
        writer.write(b'(ask-one :reply-with r1 :content "never closed')
        (discarded,) = await read_messages(reader, Parser(), 1)
        assert "incomplete message discarded" in discarded.gets("comment")
        writer.write(b"(ask-one :reply-with r2 :content (x ?v))\n")
        (answer,) = await read_messages(reader, Parser(), 1)
        assert answer.get("content") == ("x", 1)
        rest = await read_messages(reader, Parser(), 2)  # then nothing: idle close
        assert [m.name for m in rest] == ["error"] and "idle" in rest[0].gets("comment")
        assert await reader.read() == b""
        writer.close()
        async with KqmlClient("127.0.0.1", running.port, name="quiet") as quiet:
            await asyncio.sleep(0.4)  # registered agents may stay silent
            assert await quiet.ask_one("(x ?v)") == ("x", 1)
        assert running.server.stats.idle_closed == 1

    run(scenario())


def test_shared_secret_handshake(make_server) -> None:
    running = make_server(MemoryProvider([("x", 1)]), secret="s3cret")

    async def scenario() -> None:
        async with KqmlClient("127.0.0.1", running.port, name="trusted", secret="s3cret") as client:
            assert await client.ask_one("(x ?v)") == ("x", 1)
        with pytest.raises(AuthenticationFailed, match="authentication failed"):
            await KqmlClient("127.0.0.1", running.port, secret="wrong").connect()
        reader, writer = await asyncio.open_connection("127.0.0.1", running.port)
        writer.write(b"(ask-one :reply-with r1 :content (x ?v))\n")
        challenge, refusal = await read_messages(reader, Parser(), 2)
        assert challenge.name == "challenge" and len(challenge.gets("nonce")) == 32
        assert refusal.name == "error" and "authentication required" in refusal.gets("comment")
        assert await reader.read() == b""
        writer.close()
        # the documented exchange, by hand
        reader, writer = await asyncio.open_connection("127.0.0.1", running.port)
        parser = Parser()
        (challenge,) = await read_messages(reader, parser, 1)
        writer.write(encode_line(auth.answer(challenge, "s3cret", reply_with="a1").to_expr()))
        (welcome,) = await read_messages(reader, parser, 1)
        assert welcome.name == "reply" and welcome.get("in-reply-to") == "a1"
        writer.close()
        await writer.wait_closed()

    run(scenario())
    assert running.server.stats.auth_failures == 2


def test_binding_beyond_loopback_needs_a_secret() -> None:
    with pytest.raises(KqmlError, match="without a shared secret"):
        KqmlServer(MemoryProvider(), host="0.0.0.0")
    assert KqmlServer(MemoryProvider(), host="0.0.0.0", secret="s").config.secret == "s"


def test_oversized_and_over_deep_messages_over_a_socket(make_server) -> None:
    running = make_server(MemoryProvider([("x", 1)]), max_message_bytes=64 * 1024, max_depth=16)

    async def scenario() -> None:
        reader, writer = await asyncio.open_connection("127.0.0.1", running.port)
        parser = Parser()
        writer.write(b'(tell :content (blob "' + b"z" * 1_000_000 + b'"))\n')
        writer.write(b"(tell :content " + b"(" * 40 + b")" * 40 + b")\n")
        writer.write(b"(ask-one :reply-with after :content (x ?v))\n")
        await writer.drain()
        too_large, too_deep, answer = await read_messages(reader, parser, 3)
        assert "exceeds the 65536-byte limit" in too_large.gets("comment")
        assert "nesting deeper than 16" in too_deep.gets("comment")
        assert answer.get("in-reply-to") == "after" and answer.get("content") == ("x", 1)
        writer.close()

    run(scenario())
    assert running.server.stats.syntax_errors == 2


def test_malformed_messages_get_errors_with_their_reply_id(facilitator) -> None:
    async def scenario() -> None:
        reader, writer = await asyncio.open_connection("127.0.0.1", facilitator.port)
        writer.write(b"(:no-verb 1 :reply-with m1)\n(tell :reply-with m2 :content)\n(ask-one :reply-with m3)\n")
        replies = await read_messages(reader, Parser(), 3)
        assert [m.name for m in replies] == ["error"] * 3
        assert [m.get("in-reply-to") for m in replies] == ["m1", "m2", "m3"]
        assert "verb" in replies[0].gets("comment") and "has no value" in replies[1].gets("comment")
        writer.close()

    run(scenario())
    assert loads("(x)") == ("x",)


def test_server_thread_reports_a_port_in_use(facilitator) -> None:
    with pytest.raises(OSError):
        KqmlServerThread(MemoryProvider(), port=facilitator.port).start()


def test_many_concurrent_connections_ask_and_subscribe(facilitator) -> None:
    async def one(i: int) -> tuple[int, Any]:
        reader, writer = await asyncio.open_connection("127.0.0.1", facilitator.port)
        parser = Parser()
        asks = b"".join(
            encode_line(("ask-one", ":reply-with", f"c{i}-{k}", ":content", ("pose", "stand", "?x", "?y", "?h")))
            for k in range(20)
        )
        writer.write(
            asks
            + encode_line(
                ("subscribe", ":reply-with", "s", ":content", ("ask-all", ":content", ("in-zone", "?o", "?z")))
            )
        )
        await writer.drain()
        replies = await read_messages(reader, parser, 21)
        answered = sum(m.get("content") == ("pose", "stand", 42.75, 35.6, 90.0) for m in replies)
        ready.append(i)
        if len(ready) == 100:
            facilitator.provider.assert_fact(("in-zone", "chair", "door"))
        (update,) = await read_messages(reader, parser, 1)
        writer.close()
        await writer.wait_closed()
        return answered, update.get("content")

    ready: list[int] = []

    async def everyone() -> list[tuple[int, Any]]:
        return await asyncio.gather(*(one(i) for i in range(100)))

    results = run(everyone())
    assert all(answered == 20 for answered, _ in results)
    assert all(update == (("in-zone", "stand", "desk"), ("in-zone", "chair", "door")) for _, update in results)


def test_verbs_keywords_and_names_ignore_case(facilitator) -> None:
    async def scenario() -> None:
        async with KqmlClient("127.0.0.1", facilitator.port, name="Shouter") as shouter:
            reply = await shouter.request(
                Performative.from_expr(loads("(ASK-ONE :RECEIVER CONTEXT-MANAGER :CONTENT (pose stand ?x ?y ?h))"))
            )
            assert reply.name == "tell" and reply.get("content") == ("pose", "stand", 42.75, 35.6, 90.0)
            async with KqmlClient("127.0.0.1", facilitator.port, name="other") as other:
                asked = asyncio.create_task(other.ask_one("(x ?y)", receiver="SHOUTER"))
                question = await asyncio.wait_for(shouter.incoming.get(), 5)
                await shouter.reply_to(question, "TELL", "(x 1)")
                assert await asked == ("x", 1)

    run(scenario())


def test_client_keeps_the_newest_unsolicited_messages_when_its_inbox_overflows(facilitator) -> None:
    async def scenario() -> None:
        async with (
            KqmlClient("127.0.0.1", facilitator.port, name="sink") as sink,
            KqmlClient("127.0.0.1", facilitator.port, name="source") as source,
        ):
            sink.incoming = asyncio.Queue(maxsize=5)
            for n in range(12):
                await source.send(Performative("tell", [(":receiver", "sink"), (":content", ("n", n))]))
            await source.request(Performative("ask-one", [(":content", ("pose", "stand", "?x", "?y", "?h"))]))
            await sink.request(Performative("ask-one", [(":content", ("pose", "stand", "?x", "?y", "?h"))]))
            kept = [sink.incoming.get_nowait().get("content")[1] for _ in range(5)]
            assert kept == [7, 8, 9, 10, 11] and sink.incoming_dropped == 7

    run(scenario())
