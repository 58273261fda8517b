"""Fuzzing: over 100,000 mutated and random inputs, no crash, no hang, bounded memory, always resynchronized."""

from __future__ import annotations

import asyncio
import random

from hypothesis import given, settings
from hypothesis import strategies as st

from roomsense.kqml.errors import KqmlSyntaxError
from roomsense.kqml.message import Performative
from roomsense.kqml.syntax import Parser, encode_line

from .conftest import room_facts

SEEDS = [
    b"(register :name lamp)",
    b"(ask-one :sender lamp :reply-with q1 :content (pose stand ?x ?y ?h))",
    b"(ask-all :reply-with q2 :content (in-zone ?o ?z) :aspect ?o)",
    b'(tell :receiver context-manager :content (label stand "a \\"quoted\\" name"))',
    b'(tell :content (note #11"hello\nworld))',
    b"(subscribe :reply-with s1 :content (ask-if :content (near stand chair 50)))",
    b"(tell :content (object-placed |stand one| 42.7 35.6 90 -1.5e3))",
    b"(broker-one :content (ask-one :content (weather paris ?t)) :reply-with b1)",
    b"(stream-all :reply-with t1 :content (trajectory stand 1700000000 1700000060 ?points))",
    b"(tell :content (quoted '(a b) `(c ,d)))",
]
GOOD = b"(ask-one :reply-with good :content (pose stand ?x ?y ?h))\n"
SPECIAL = b"()\"|#\\' `,:?\n \x00\xff\xc3"


def mutate(rng: random.Random, data: bytes) -> bytes:
    buf = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        choice = rng.random()
        pos = rng.randrange(len(buf) + 1) if buf else 0
        if choice < 0.3 and buf:
            del buf[min(pos, len(buf) - 1)]
        elif choice < 0.55:
            buf.insert(pos, rng.choice(SPECIAL))
        elif choice < 0.75 and buf:
            buf[min(pos, len(buf) - 1)] = rng.randrange(256)
        elif choice < 0.85:
            buf[pos:pos] = rng.choice(SEEDS)[: rng.randint(1, 30)]
        elif choice < 0.93:
            buf[pos:pos] = b"(" * rng.randint(1, 80)
        else:
            buf[pos:pos] = b"#" + str(rng.randint(0, 10**7)).encode() + b'"'
    return bytes(buf)


def feed_in_chunks(parser: Parser, rng: random.Random, data: bytes) -> list:
    out: list = []
    pos = 0
    while pos < len(data):
        size = rng.choice((1, 3, 17, 4096))
        out += parser.feed(data[pos : pos + size])
        pos += size
    return out


def test_one_hundred_thousand_mutated_messages_straight_into_the_parser() -> None:
    rng = random.Random(20261212)
    parser = Parser(max_message_bytes=4096, max_depth=32)
    errors = recovered_by_reset = 0
    for i in range(100_000):
        data = mutate(rng, rng.choice(SEEDS)) + b"\n"
        out = parser.feed(data) if i % 10 else feed_in_chunks(parser, rng, data)
        errors += sum(isinstance(item, KqmlSyntaxError) for item in out)
        assert all(type(item) is tuple or isinstance(item, KqmlSyntaxError) for item in out)
        assert parser.buffered_bytes <= 4096 + 4096  # bounded: at most one message plus one chunk
        if parser.pending:  # an open string or list swallows what follows: the server's partial timeout resets it
            parser.reset()
            recovered_by_reset += 1
        follow = parser.feed(GOOD)
        assert follow and follow[-1] == (
            "ask-one",
            ":reply-with",
            "good",
            ":content",
            ("pose", "stand", "?x", "?y", "?h"),
        )
    assert errors > 20_000 and recovered_by_reset > 1_000


class ExactParser(Parser):
    """The parser with its fast paths turned off: the reference the fast paths must agree with."""

    __slots__ = ()

    def _fast(self, buf: bytes, pos: int, out: list) -> int:
        return pos

    def _fast_raw(self, buf: bytes, pos: int, out: list, raws: dict) -> int:
        return pos


def test_fast_paths_agree_with_the_exact_parser_on_mutated_streams() -> None:
    rng = random.Random(99)
    for _ in range(300):
        stream = b"".join(
            (mutate(rng, rng.choice(SEEDS)) if rng.random() < 0.3 else rng.choice(SEEDS)) + b"\n" for _ in range(40)
        )
        fast, exact = Parser(max_message_bytes=2048, max_depth=24), ExactParser(max_message_bytes=2048, max_depth=24)
        fast_raw, exact_raw = (
            Parser(max_message_bytes=2048, max_depth=24),
            ExactParser(max_message_bytes=2048, max_depth=24),
        )
        fast_out: list = []
        exact_out: list = []
        fast_raw_out: list = []
        exact_raw_out: list = []
        pos = 0
        while pos < len(stream):
            size = rng.choice((1, 5, 64, 700, 5000))
            fast_out += fast.feed(stream[pos : pos + size])
            exact_out += exact.feed(stream[pos : pos + size])
            fast_raw_out += fast_raw.feed_raw(stream[pos : pos + size])
            exact_raw_out += exact_raw.feed_raw(stream[pos : pos + size])
            pos += size
        assert [_comparable(item) for item in fast_out] == [_comparable(item) for item in exact_out]
        assert fast.pending == exact.pending
        # with their bytes: the same messages, and the same bytes for each on both paths
        assert [_comparable(item) for item, _ in fast_raw_out] == [_comparable(item) for item in exact_out]
        assert [raw for _, raw in fast_raw_out] == [raw for _, raw in exact_raw_out]
        assert all(Parser().feed(raw) == [item] for item, raw in fast_raw_out if type(item) is tuple)


def _comparable(item: object) -> object:
    if isinstance(item, KqmlSyntaxError):
        return (type(item).__name__, item.reason, item.offset)
    return repr(item)


@settings(max_examples=3000, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_crash_and_the_next_message_parses(data: bytes) -> None:
    parser = Parser(max_message_bytes=512, max_depth=16)
    out = parser.feed(data)
    assert all(type(item) is tuple or isinstance(item, KqmlSyntaxError) for item in out)
    assert parser.buffered_bytes <= 512 + len(data)
    parser.reset()
    assert parser.feed(b"(ok)") == [("ok",)]


def test_endless_garbage_keeps_memory_bounded() -> None:
    parser = Parser(max_message_bytes=10_000, max_depth=64)
    errors = 0
    for chunk in (b"(" * 65536, b'"' + b"a" * 65535, b"#99999999999", b"|" + b"b" * 65535):
        parser.reset()
        for _ in range(50):
            errors += sum(isinstance(item, KqmlSyntaxError) for item in parser.feed(chunk))
            assert parser.buffered_bytes <= 10_000 + len(chunk)
    assert errors >= 4


def test_mutated_messages_through_a_real_socket_get_errors_and_the_connection_stays_usable(
    make_server, start_peer, tmp_path
) -> None:
    running = make_server(room_facts(), partial_timeout=0.05, max_message_bytes=4096, max_depth=32)
    rng = random.Random(7)
    closed_frames: list[bytes] = []
    open_frames: list[bytes] = []
    while len(closed_frames) < 3000 or len(open_frames) < 40:
        data = mutate(rng, rng.choice(SEEDS)) + b"\n"
        probe = Parser(max_message_bytes=4096, max_depth=32)
        probe.feed(data)
        (open_frames if probe.pending else closed_frames).append(data)
    open_frames = open_frames[:40]

    received = bytearray()

    async def pipelined() -> tuple[int, int, int]:
        reader, writer = await asyncio.open_connection("127.0.0.1", running.port)
        parser = Parser()
        expected_errors = 0
        payload = bytearray()
        for i, data in enumerate(closed_frames[:3000]):
            items = Parser(max_message_bytes=4096, max_depth=32).feed(data)
            for item in items:
                if isinstance(item, KqmlSyntaxError):
                    expected_errors += 1
                else:
                    try:
                        Performative.from_expr(item)
                    except Exception:
                        expected_errors += 1
            payload += data + encode_line(
                ("ask-one", ":reply-with", f"good-{i}", ":content", ("in-zone", "stand", "?z"))
            )
        writer.write(bytes(payload))
        await writer.drain()
        answered: set[str] = set()
        errors = 0
        while len(answered) < 3000:
            chunk = await asyncio.wait_for(reader.read(1 << 16), 20)
            assert chunk, "the server closed the connection"
            received.extend(chunk)
            for item in parser.feed(chunk):
                assert type(item) is tuple, item  # everything the server sends is well-formed
                message = Performative.from_expr(item)
                tag = message.get("in-reply-to")
                if message.name == "error":
                    errors += 1
                elif isinstance(tag, str) and tag.startswith("good-"):
                    assert message.get("content") == ("in-zone", "stand", "desk")
                    answered.add(tag)
        writer.close()
        await writer.wait_closed()
        return len(answered), errors, expected_errors

    answered, errors, expected_errors = asyncio.run(pipelined())
    assert answered == 3000
    assert errors >= expected_errors > 300
    # every reply to the mutated stream, errors quoting the garbage included, parses with pykqml's reader
    path = tmp_path / "fuzz-replies.kqml"
    path.write_bytes(bytes(received))
    verdict = start_peer("pykqml_read_file.py", str(path)).read(timeout=60)
    assert "error" not in verdict, verdict
    assert verdict["count"] == len(Parser().feed(bytes(received))) >= 3000 + expected_errors

    async def one_by_one() -> int:
        reader, writer = await asyncio.open_connection("127.0.0.1", running.port)
        parser = Parser()
        recovered = 0
        for i, data in enumerate(open_frames):
            writer.write(data)
            await writer.drain()
            await asyncio.wait_for(_until_error(reader, parser), 10)  # the open message is dropped after 0.05 s
            writer.write(encode_line(("ask-one", ":reply-with", f"after-{i}", ":content", ("in-zone", "stand", "?z"))))
            await writer.drain()
            if await asyncio.wait_for(_until_reply(reader, parser, f"after-{i}"), 10):
                recovered += 1
        writer.close()
        await writer.wait_closed()
        return recovered

    assert asyncio.run(one_by_one()) == len(open_frames)
    assert running.server.stats.partial_discarded >= len(open_frames)


async def _until_error(reader: asyncio.StreamReader, parser: Parser) -> None:
    while True:
        for item in parser.feed(await reader.read(1 << 16)):
            if Performative.from_expr(item).name == "error" and "incomplete message" in str(item):
                return


async def _until_reply(reader: asyncio.StreamReader, parser: Parser, tag: str) -> bool:
    while True:
        for item in parser.feed(await reader.read(1 << 16)):
            message = Performative.from_expr(item)
            if message.get("in-reply-to") == tag:
                return message.get("content") == ("in-zone", "stand", "desk")
