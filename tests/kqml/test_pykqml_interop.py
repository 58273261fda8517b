"""pykqml (the most used Python KQML library) against our facilitator, in real subprocesses over TCP."""

from __future__ import annotations

import asyncio
from pathlib import Path

from roomsense.kqml.client import KqmlClient
from roomsense.kqml.message import Performative
from roomsense.kqml.syntax import KString, Parser


def _ask(peer, text: str) -> dict:
    peer.write(f"send {text}")
    assert peer.read()["verb"] == "sent"
    peer.write("read")
    return peer.read()


def test_pykqml_module_registers_bare_asks_and_gets_sorry_and_errors(facilitator, start_peer) -> None:
    peer = start_peer("pykqml_asker.py", str(facilitator.port), "py-lamp")
    assert peer.read()["verb"] == "connected"

    reply = _ask(peer, "(ask-one :reply-with q1 :content (pose stand ?x ?y ?h))")
    assert reply["verb"] == "tell"
    assert reply["in_reply_to"] == "q1"
    assert reply["content"] == "(pose stand 42.75 35.6 90.0)"
    # the bare (register :name py-lamp) bound the connection: replies are addressed to it
    assert ":receiver py-lamp" in reply["text"]

    assert _ask(peer, "(ask-if :reply-with q2 :content (in-zone stand desk))")["content"] == "true"
    assert _ask(peer, "(ask-if :reply-with q3 :content (in-zone stand door))")["verb"] == "sorry"
    assert _ask(peer, "(ask-one :reply-with q4 :content (pose sofa ?x ?y ?h))")["verb"] == "sorry"

    everything = _ask(peer, "(ask-all :reply-with q5 :content (pose ?o ?x ?y ?h))")
    assert everything["content"] == "((pose stand 42.75 35.6 90.0) (pose chair 120.0 80.5 180.0))"

    unknown = _ask(peer, "(ask-one :reply-with q6 :content (teleport stand ?where))")
    assert unknown["verb"] == "error" and unknown["in_reply_to"] == "q6"
    assert "unknown predicate 'teleport'" in unknown["comment"]

    no_content = _ask(peer, "(ask-one :reply-with q7)")
    assert no_content["verb"] == "error" and "needs a :content" in no_content["comment"]

    peer.write('raw (ask-one :reply-with q8 :content #x"bad")')
    assert peer.read()["verb"] == "sent"
    peer.write("read")
    syntax = peer.read()
    assert syntax["verb"] == "error" and "syntax error" in syntax["comment"]
    # the connection is still usable after the error
    assert _ask(peer, "(ask-one :reply-with q9 :content (in-zone stand ?z))")["content"] == "(in-zone stand desk)"


def test_pykqml_module_subscribes_and_receives_updates(facilitator, start_peer) -> None:
    peer = start_peer("pykqml_asker.py", str(facilitator.port), "py-watcher")
    assert peer.read()["verb"] == "connected"
    first = _ask(peer, "(subscribe :reply-with s1 :content (ask-one :content (pose stand ?x ?y ?h)))")
    assert first["verb"] == "tell" and first["in_reply_to"] == "s1"
    assert first["content"] == "(pose stand 42.75 35.6 90.0)"

    facilitator.provider.assert_fact(("pose", "stand", 50.0, 36.0, 45.0))
    peer.write("read")
    update = peer.read()
    assert update["verb"] == "tell" and update["in_reply_to"] == "s1"
    assert update["content"] == "(pose stand 50.0 36.0 45.0)"

    facilitator.provider.retract_fact(("pose", "stand", 50.0, 36.0, 45.0))
    peer.write("read")
    assert peer.read()["verb"] == "sorry"

    discarded = _ask(peer, "(discard :in-reply-to s1 :reply-with d1)")
    assert discarded["verb"] == "reply" and discarded["in_reply_to"] == "d1"
    facilitator.provider.assert_fact(("pose", "stand", 1.0, 2.0, 3.0))
    # after discard no update comes; the next message read is the answer to this ask
    reply = _ask(peer, "(ask-one :reply-with q1 :content (pose stand ?x ?y ?h))")
    assert reply["in_reply_to"] == "q1" and reply["content"] == "(pose stand 1.0 2.0 3.0)"


def test_our_client_asks_a_pykqml_agent_through_the_facilitator(facilitator, start_peer) -> None:
    agent = start_peer("pykqml_agent.py", str(facilitator.port), "weather-agent")
    assert agent.read()["verb"] == "ready"

    async def scenario() -> dict:
        async with KqmlClient("127.0.0.1", facilitator.port, name="planner", timeout=10) as client:
            results: dict = {}
            results["direct"] = await client.ask_one("(weather paris ?t)", receiver="weather-agent")
            results["unknown-city"] = await client.ask_one("(weather lima ?t)", receiver="weather-agent")
            ask = Performative("ask-one", [(":content", ("weather", "?city", "?celsius"))]).to_expr()
            recommend = await client.request(Performative("recommend-one", [(":content", ask)]), receiver=None)
            results["recommend"] = recommend.get("content")
            recruit = Performative("ask-one", [(":content", ("weather", "oslo", "?t"))]).to_expr()
            recruited = await client.request(Performative("recruit-one", [(":content", recruit)]))
            results["recruit"] = (recruited.get("sender"), recruited.get("content"))
            brokered = await client.request(Performative("broker-one", [(":content", recruit)]))
            results["broker"] = (brokered.get("sender"), brokered.get("content"))
            await client.tell(("pose", "stand", 10.0, 20.0, 30.0))
            results["pose"] = await client.ask_one("(pose stand ?x ?y ?h)")
            forwarded = Performative("tell", [(":content", ("weather", "rome", 25))]).to_expr()
            await client.send(Performative("forward", [(":to", "weather-agent"), (":content", forwarded)]))
            return results

    results = asyncio.run(scenario())
    assert results["direct"] == ("weather", "paris", 21)
    assert results["unknown-city"] is None
    assert results["recommend"] == "weather-agent"
    assert results["recruit"] == ("weather-agent", ("weather", "oslo", 4))
    assert results["broker"] == ("facilitator", ("weather", "oslo", 4))
    assert results["pose"] == ("pose", "stand", 10.0, 20.0, 30.0)
    assert agent.read() == {"verb": "told", "content": "(weather rome 25)"}


def test_everything_the_server_sends_parses_with_pykqml_reader(facilitator, start_peer, tmp_path: Path) -> None:
    """Record a session's raw bytes (answers, errors, updates, odd values) and parse them with pykqml."""
    # pykqml peeks one byte at a time in tokens, so it reads no non-ASCII symbol: "küche" is a string here
    facilitator.provider.assert_fact(
        ("label", "stand", KString('say "hi"\nthen\\go'), KString("küche"), "my stand", "42")
    )

    async def record() -> bytes:
        reader, writer = await asyncio.open_connection("127.0.0.1", facilitator.port)
        lines = [
            b"(register :name recorder)",
            b"(ask-one :reply-with a1 :content (pose stand ?x ?y ?h))",
            b"(ask-all :reply-with a2 :content (label ?o ?text ?room ?n ?m))",
            b"(stream-all :reply-with a3 :content (pose ?o ?x ?y ?h))",
            b"(ask-one :reply-with a4 :content (nothing ?x))",
            b'(ask-one :reply-with a5 :content #x"broken")',
            # pykqml 1.3 splits a barred name at its spaces (TRIPS's readers do not): bars without one here
            b"(ask-one :reply-with |Odd.Reply| :content (pose stand ?x ?y ?h))",
            b"(ask-one :reply-with (a list) :content (pose stand ?x ?y ?h))",
            b"(tell :reply-with a6 :content (in-zone chair door))",
            b"(subscribe :reply-with a7 :content (ask-all :content (in-zone ?o ?z)))",
            b"(tell :content (in-zone sofa hall))",
            b"(frobnicate :reply-with a8)",
            b"(ask-one :content (pose stand ?x ?y ?h)",
            b") stray-token",
            b"(eos)",
        ]
        writer.write(b"\n".join(lines) + b"\n")
        await writer.drain()
        data = b""
        while len(Parser().feed(data)) < 15:
            data += await asyncio.wait_for(reader.read(65536), 10)
        writer.close()
        await writer.wait_closed()
        return data

    data = asyncio.run(record())
    path = tmp_path / "server-output.kqml"
    path.write_bytes(data)
    peer = start_peer("pykqml_read_file.py", str(path))
    result = peer.read()
    assert "error" not in result, result
    ours = Parser().feed(data)
    assert all(type(item) is tuple for item in ours)
    assert result["count"] == len(ours) == 15
    texts = result["messages"]
    assert any(":content (pose stand 42.75 35.6 90.0)" in t for t in texts)
    assert any(":in-reply-to |Odd.Reply|" in t for t in texts)
    assert any('"unknown predicate' in t for t in texts)
    # the string goes out quoted with its raw newline; pykqml keeps an escaped backslash as two
    # backslashes and re-escapes only '"', so it writes back exactly what it read
    assert any('say \\"hi\\"\nthen\\\\go' in t for t in texts)
