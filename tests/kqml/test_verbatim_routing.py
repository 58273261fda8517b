"""Routing is verbatim: what the facilitator passes on between agents is the sender's bytes, envelope aside."""

from __future__ import annotations

from roomsense.kqml.syntax import dumps, loads

from .trips_reading import trips_read
from .wire import Wire, get, run

# a TRIPS module's message: newlines, tabs, a comment, a barred name with a space, a counted string,
# a number in its own spelling; what roomsense's writer would write differs from it in each
WRITTEN = (
    b"(tell\n :sender parser ; the parser speaks\n :receiver lexicon\n"
    b'\t:content (word "h\xc3\xa9llo" :lex ONT::|New York| :score 1e3 :note #8"say \\ \xc3\xa9)\n'
    b")"
)


def test_a_routed_message_arrives_byte_for_byte_as_its_sender_wrote_it(facilitator) -> None:
    async def scenario() -> None:
        parser = await Wire.open(facilitator.port, "parser")
        lexicon = await Wire.open(facilitator.port, "lexicon")
        await parser.send(WRITTEN)
        message, raw = await lexicon.next_raw()
        assert raw == WRITTEN
        assert dumps(message).encode() != WRITTEN  # re-serializing would have changed it
        # a message without :sender gets the connection's name, appended; nothing else changes
        await parser.send(b"(tell :receiver lexicon\n\t:content (w ONT::|A B|)   )")
        assert (await lexicon.next_raw())[1] == b"(tell :receiver lexicon\n\t:content (w ONT::|A B|)    :sender parser)"
        # a :sender naming another agent is rewritten in place
        await parser.send(b"(tell :sender lexicon :receiver lexicon :content (w 1.50))")
        assert (await lexicon.next_raw())[1] == b"(tell :sender parser :receiver lexicon :content (w 1.50))"
        await parser.close()
        await lexicon.close()

    run(scenario())


def test_forward_broadcast_and_pattern_copies_are_verbatim(facilitator) -> None:
    inner = b'(tell  :content (alarm  ONT::|Fire Alarm| "r\xc3\xa9sum\xc3\xa9")\n  ; sounded\n)'

    async def scenario() -> None:
        sender = await Wire.open(facilitator.port, "sender")
        to = await Wire.open(facilitator.port, "to")
        watcher = await Wire.open(facilitator.port, "watcher")
        await watcher.ask("(subscribe :reply-with {tag} :content (tell &key :content (alarm . *)))")

        await sender.send(b"(forward :to to :content " + inner + b")")
        assert (await to.next_raw())[1] == inner[:-1] + b" :receiver to :sender sender)"

        await sender.send(b"(broadcast :content " + inner + b")")
        expected = inner[:-1] + b" :sender sender)"
        assert (await to.next_raw())[1] == expected
        assert (await watcher.next_raw())[1] == expected

        await sender.send(inner)  # no :receiver: a selective broadcast, copied to the pattern's subscriber
        assert (await watcher.next_raw())[1] == expected
        for wire in (sender, to, watcher):
            await wire.close()

    run(scenario())


def test_brokered_asks_and_their_answers_keep_their_bytes(facilitator) -> None:
    async def scenario() -> None:
        agent = await Wire.open(facilitator.port, "thermo")
        await agent.ask("(advertise :reply-with {tag} :content (ask-one :content (temperature ?room ?c)))")
        asker = await Wire.open(facilitator.port, "asker")
        ask = b"(ask-one :content (temperature   |Room 101| ?c) ; which one\n)"
        await asker.send(b"(broker-one :reply-with b1 :content " + ask + b")")
        message, raw = await agent.next_raw()
        tag = get(message, ":reply-with")
        assert raw == ask[:-1] + f" :sender facilitator :receiver thermo :reply-with {tag})".encode()
        answer = f"(tell :receiver facilitator\n  :in-reply-to {tag}\n  :content (temperature |Room 101| 21.50))"
        await agent.send(answer)
        relayed = (await asker.next_raw())[1]
        expected = b"(tell :receiver asker\n  :in-reply-to b1\n  :content (temperature |Room 101| 21.50)"
        assert relayed == expected + b" :sender facilitator)"
        for wire in (agent, asker):
            await wire.close()

    run(scenario())


def test_trips_reads_what_arrives_as_it_reads_what_was_sent(facilitator) -> None:
    sent = b'(tell :receiver b :content (utterance "Where is \\"Room 101\\"?" ONT::|GO-TO| W::|NEW YORK| .5))'

    async def scenario() -> bytes:
        a = await Wire.open(facilitator.port, "a")
        b = await Wire.open(facilitator.port, "b")
        await a.send(sent)
        raw = (await b.next_raw())[1]
        await a.close()
        await b.close()
        return raw

    arrived = run(scenario())
    assert trips_read(arrived.decode())[:5] == trips_read(sent.decode())
    assert trips_read(arrived.decode(), python=True)[:5] == trips_read(sent.decode(), python=True)
    assert loads(arrived)[:5] == loads(sent)
