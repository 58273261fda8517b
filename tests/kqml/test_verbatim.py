"""A message keeps its sender's bytes: the parser gives them, a performative writes them back but for what changed."""

from __future__ import annotations

import random

import pytest

from roomsense.kqml.message import Performative
from roomsense.kqml.syntax import KString, Parser, element_spans

from .material import CASES

TRIPS_STYLE = (
    b"(tell\n :sender parser ; who says it\n"
    b'\t:content (word "h\xc3\xa9" :lex ONT::|New York| :w 1e3 :c #6"a)b\xc3\xa9c)\n'
    b"\t:reply-with  r-7\n)"
)


def read(data: bytes) -> Performative:
    ((expr, raw),) = Parser().feed_raw(data)
    return Performative.from_expr(expr, raw=raw)


def test_feed_raw_gives_each_message_its_bytes_whatever_the_chunking() -> None:
    data = b"  " + TRIPS_STYLE + b"\n(ask-one :content (x))(tell :content |a b|) ; trailing\n"
    for size in (1, 2, 3, 7, 64, len(data)):
        parser = Parser()
        items = []
        for at in range(0, len(data), size):
            items += parser.feed_raw(data[at : at + size])
        assert [raw for _, raw in items] == [TRIPS_STYLE, b"(ask-one :content (x))", b"(tell :content |a b|)"]
        assert items[0][0] == Parser().feed(data)[0]


def test_an_unchanged_message_is_written_as_it_was_read() -> None:
    message = read(TRIPS_STYLE)
    assert message.encode() == TRIPS_STYLE + b"\n"
    assert message.raw == TRIPS_STYLE


def test_changed_keywords_are_rewritten_in_place_and_new_ones_appended() -> None:
    message = read(TRIPS_STYLE)
    message.set("sender", "lexicon")
    message.set("receiver", "planner")
    message.remove("reply-with")
    assert message.encode() == (
        b"(tell\n :sender lexicon ; who says it\n"
        b'\t:content (word "h\xc3\xa9" :lex ONT::|New York| :w 1e3 :c #6"a)b\xc3\xa9c)\n'
        b" :receiver planner)\n"
    )


def test_the_inner_message_keeps_its_bytes_too() -> None:
    outer = read(b"(forward :to b :content (tell  :content  (x ; odd\n y)))")
    assert outer.raw_value(":CONTENT") == b"(tell  :content  (x ; odd\n y))"
    inner = outer.inner()
    inner.set("receiver", "b")
    assert inner.encode() == b"(tell  :content  (x ; odd\n y) :receiver b)\n"
    assert outer.raw_value("to") == b"b" and outer.raw_value("missing") is None


def test_a_changed_verb_or_a_built_message_is_written_by_the_serializer() -> None:
    message = read(b"(tell   :content (x))")
    message.verb = "untell"
    assert message.encode() == b"(untell :content (x))\n"
    built = Performative("tell", [(":content", ("x",))])
    assert built.raw is None and built.encode() == b"(tell :content (x))\n"


def test_a_copy_keeps_the_bytes_and_goes_its_own_way() -> None:
    message = read(b"(tell :content  (x))")
    twin = message.copy()
    twin.set("sender", "b")
    assert message.encode() == b"(tell :content  (x))\n"
    assert twin.encode() == b"(tell :content  (x) :sender b)\n"


def test_a_new_value_is_written_as_the_serializer_writes_it() -> None:
    message = read(b'(tell :comment #3"abc :content (x))')
    message.set("comment", KString("línea\nnueva"))
    assert message.encode() == '(tell :comment "línea\nnueva" :content (x))\n'.encode()


@pytest.mark.parametrize(
    ("raw", "spans"),
    [
        (b"(a b)", [(1, 2), (3, 4)]),
        (b"( a  '(b c) #2\"x) ;c\n |d e|f)", [(2, 3), (5, 11), (12, 17), (22, 28)]),
    ],
)
def test_element_spans_cover_each_element(raw: bytes, spans: list[tuple[int, int]]) -> None:
    found, close = element_spans(raw)
    assert found == spans and raw[close : close + 1] == b")" and close == len(raw) - 1


def test_raw_bytes_are_the_same_on_the_fast_and_the_exact_paths() -> None:
    forms = [case.text.encode() for case in CASES] + [
        TRIPS_STYLE,
        b"(tell :content (pose stand 42.75 35.6 90))",
        b'(error :comment "a \\"quoted\\" (paren" :in-reply-to q1)',
        b"(ask-one :reply-with q1 :content (in-zone ?o ?z))",
    ]
    rng = random.Random(3)
    data = b"".join(rng.choice(forms) + rng.choice([b"\n", b" ", b"\n\n", b"\t"]) for _ in range(400))
    whole = Parser().feed_raw(data)
    assert len(whole) == 400
    at = 0
    for item, raw in whole:
        assert type(item) is tuple and Parser().feed(raw) == [item]
        at = data.index(raw, at) + len(raw)  # in stream order, each exactly as it stands in the stream
    for size in (1, 5, 333, 4096):
        parser = Parser()
        pieces: list = []
        for start in range(0, len(data), size):
            pieces += parser.feed_raw(data[start : start + size])
        assert pieces == whole
