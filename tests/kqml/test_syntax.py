"""The KQML language: parsing in arbitrary chunks, serializing, limits and resynchronization."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roomsense.kqml.errors import KqmlSyntaxError, MalformedMessage, MessageTooLarge, NestingTooDeep, SerializeError
from roomsense.kqml.message import Performative
from roomsense.kqml.syntax import KString, Parser, Quote, dumps, encode_line, loads, loads_all


def test_parses_every_form_pykqml_writes() -> None:
    text = (
        b'(tell :sender Stand :content (pose stand 42.75 35.6 90) :note "say \\"hi\\"\nbye" '
        b":n #6\"h\xc3\xa9llo :s |two words| :q '(1 2) :b `(a ,b) :neg -3 :exp 1e3 :dot .5)"
    )
    (expr,) = loads_all(text)
    message = Performative.from_expr(expr)
    assert message.get("content") == ("pose", "stand", 42.75, 35.6, 90)
    assert message.get("note") == KString('say "hi"\nbye') and type(message.get("note")) is KString
    assert message.get("n") == "héllo"
    assert message.get("s") == "|two words|" and type(message.get("s")) is str
    assert message.get("q") == Quote("'", (1, 2))
    assert message.get("b") == Quote("`", ("a", Quote(",", "b")))
    assert (message.get("neg"), message.get("exp"), message.get("dot")) == (-3, 1000.0, 0.5)


def test_keyword_lookup_ignores_case_and_colon_like_pykqml() -> None:
    message = Performative.from_expr(loads("(ASK-ONE :Reply-With r1 :CONTENT (pose ?o))"))
    assert message.name == "ask-one" and message.head() == "ASK-ONE"
    assert message.get("reply-with") == message.get(":REPLY-WITH") == "r1"
    assert message.gets("content") == "(pose ?o)"
    message.sets("comment", "done")
    assert message.to_string() == '(ASK-ONE :Reply-With r1 :CONTENT (pose ?o) :comment "done")'


@pytest.mark.parametrize(
    "text, problem",
    [
        ("()", "non-empty"),
        ("(:sender x)", "verb"),
        ("(tell :content)", "has no value"),
        ("(tell content x)", ":keyword"),
    ],
)
def test_performative_shape_is_checked(text: str, problem: str) -> None:
    with pytest.raises(MalformedMessage, match=problem):
        Performative.from_expr(loads(text))


def test_framing_is_by_parentheses_never_by_newline() -> None:
    parser = Parser()
    assert parser.feed(b'(tell :content "line one\n') == []
    assert parser.feed(b'line two")\n(ask-one\n :content\n (x))') == [
        ("tell", ":content", KString("line one\nline two")),
        ("ask-one", ":content", ("x",)),
    ]


def test_serializer_writes_strings_quoted_and_symbols_as_tokens() -> None:
    value = ("tell", ":content", ("label", "küche", KString("Grüße"), KString('a "b"'), "42", "", 1.5, -2, None, True))
    text = dumps(value)
    assert text == '(tell :content (label küche "Grüße" "a \\"b\\"" |42| || 1.5 -2 nil true))'
    assert encode_line(value).endswith(b")\n") and encode_line(value).count(b"\n") == 1
    # a string is never counted: a newline, a backslash and UTF-8 go out as they are, in quotes
    assert dumps(KString("<ekb>💩</ekb>\nC:\\tmp")) == '"<ekb>💩</ekb>\nC:\\\\tmp"'
    # a symbol that is not a token goes in bars and reads back with them, as every KQML reader reads it
    assert dumps("two words") == "|two words|" and loads("|two words|") == "|two words|"
    assert dumps(";x") == "|;x|" and dumps("a\u2003b") == "|a\u2003b|"


def test_symbols_keep_their_bars_as_written() -> None:
    text = "(tell :content (w ONT::|TOKEN| Penn::|:| ONT::|New York| |foo| |a b|c))"
    assert loads(text)[2] == ("w", "ONT::|TOKEN|", "Penn::|:|", "ONT::|New York|", "|foo|", "|a b|c")
    assert dumps(loads(text)) == text


def test_a_symbol_with_an_unpaired_bar_is_refused_naming_it() -> None:
    with pytest.raises(SerializeError, match=r"symbol 'a\|b' has an unpaired '\|'"):
        dumps(("tell", ":content", "a|b"))


def test_comments_are_skipped_where_an_element_may_start() -> None:
    text = b"; a file of messages\n(tell ; who\n :content (a;b c) ; (not this\n)\n; done\n"
    assert loads_all(text) == [("tell", ":content", ("a;b", "c"))]
    parser = Parser()
    assert parser.feed(b"(tell :content x ; a comment still open") == []
    assert parser.feed(b" (\n)") == [("tell", ":content", "x")]


def test_counted_strings_count_bytes() -> None:
    assert loads('(tell :content #7"<ekb>é)') == ("tell", ":content", KString("<ekb>é"))
    assert loads('(tell :content #8"\U0001f4a9abcd)') == ("tell", ":content", KString("\U0001f4a9abcd"))
    # the written form is quoted, whatever the input was
    assert dumps(loads('(tell :content #3"a\nb)')) == '(tell :content "a\nb")'
    with pytest.raises(KqmlSyntaxError, match="not valid UTF-8"):
        loads(b'(tell :content #1"\xc3\xa9)')


@pytest.mark.parametrize("bad", [math.nan, math.inf, object(), KString("\ud800")])
def test_values_without_a_kqml_form_are_refused(bad: object) -> None:
    with pytest.raises(SerializeError):
        dumps(("tell", ":content", ("x", bad)))


def test_oversized_message_is_refused_then_the_next_one_parses() -> None:
    parser = Parser(max_message_bytes=1000)
    out = parser.feed(b'(tell :content "' + b"x" * 600)
    out += parser.feed(b"x" * 600)
    assert parser.buffered_bytes == 0  # the rejected message is skipped without being kept
    out += parser.feed(b'" (nested (parens)) ")")\n(ask-one :content (ok))')
    assert isinstance(out[0], MessageTooLarge) and "1000-byte" in str(out[0])
    assert out[1:] == [("ask-one", ":content", ("ok",))]


def test_too_deep_message_is_refused_then_the_next_one_parses() -> None:
    parser = Parser(max_depth=8)
    out = parser.feed(b"(a " + b"(" * 20 + b'")"' + b")" * 20 + b")(b)")
    assert isinstance(out[0], NestingTooDeep) and "deeper than 8" in str(out[0])
    assert out[1:] == [("b",)]


def test_huge_counted_string_is_skipped_without_buffering() -> None:
    parser = Parser(max_message_bytes=100)
    out = parser.feed(b'(tell :content #1000000"')
    for _ in range(100):
        out += parser.feed(b"()" * 5000)
        assert parser.buffered_bytes == 0
    out += parser.feed(b")(ok)")
    assert isinstance(out[0], MessageTooLarge)
    assert out[1:] == [("ok",)]


@pytest.mark.parametrize(
    "bad, reason",
    [
        (b'(tell :content #12x"abc")', "counted string"),
        (b"(tell :content \x01)", "unexpected byte 0x01"),
        (b"(tell :content '))", "quote mark"),
        (b"stray (", "expected '('"),
        (b")", "unbalanced"),
        (b'(tell :content "\xff\xfe")', "UTF-8"),
    ],
)
def test_errors_name_what_and_where_and_the_stream_resynchronizes(bad: bytes, reason: str) -> None:
    parser = Parser()
    out = parser.feed(bad + b"\n(ok 1)") + parser.feed(b")(ok 2)")
    errors = [item for item in out if isinstance(item, KqmlSyntaxError)]
    assert errors and reason in str(errors[0]) and errors[0].offset >= 0
    assert out[-1] == ("ok", 2)


@pytest.mark.parametrize("chunk", [1, 7, 100, 4096, 65536])
def test_fast_and_exact_paths_agree_whatever_the_chunking(chunk: int) -> None:
    forms = [
        b"(tell :content (pose stand 42.75 35.6 90))",
        b'(tell :content (note #6"h\xc3\xa9llo "plain" |odd sym| ONT::|New York|)) ; a comment (',
        b"(tell :content (quoted '(a b) `(c ,d)))",
        b'(tell :content "a \\"quoted\\" \\\\ string")',
        b"(ask-one :reply-with q1 :content (in-zone ?o ?z))",
    ]
    data = b"\n".join(forms * 400) + b"\n"
    whole = Parser().feed(data)
    parser = Parser()
    pieces: list = []
    for pos in range(0, len(data), chunk):
        pieces += parser.feed(data[pos : pos + chunk])
    assert len(whole) == 2000 and pieces == whole
    assert whole[1][2] == ("note", KString("héllo"), KString("plain"), "|odd sym|", "ONT::|New York|")
    assert whole[3][2] == KString('a "quoted" \\ string')


def test_reset_drops_an_open_message() -> None:
    parser = Parser()
    assert parser.feed(b'(tell :content "never closed') == []
    assert parser.pending
    parser.reset()
    assert not parser.pending
    assert parser.feed(b"(ok)") == [("ok",)]


# ---------------------------------------------------------------- properties

any_text = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12)
# symbols as the reader gives them: plain tokens, barred names, tokens with barred parts
symbols = any_text.filter(lambda t: "|" not in t).map(lambda t: loads(dumps(t))) | any_text.filter(
    lambda t: "|" not in t
).map(lambda t: f"ONT::|{t}|")
strings = any_text.map(KString)
numbers = st.integers(min_value=-(10**30), max_value=10**30) | st.floats(allow_nan=False, allow_infinity=False)
atoms = symbols | strings | numbers
values = st.recursive(
    atoms,
    lambda inner: (
        st.lists(inner, max_size=6).map(tuple) | st.tuples(st.sampled_from("'`,"), inner).map(lambda pair: Quote(*pair))
    ),
    max_leaves=30,
)
messages = st.tuples(st.sampled_from(["tell", "ask-one", "reply"]), st.lists(values, max_size=6)).map(
    lambda pair: (pair[0], *(item for i, v in enumerate(pair[1]) for item in (f":k{i}", v)))
)


def _same(a: object, b: object) -> bool:
    if type(a) is not type(b):
        return False
    if type(a) is tuple:
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if type(a) is Quote:
        return a.mark == b.mark and _same(a.value, b.value)
    return a == b or (type(a) is float and math.isclose(a, b))


@settings(max_examples=400, deadline=None)
@given(messages)
def test_serialize_then_parse_gives_the_same_data(message: tuple) -> None:
    (back,) = loads_all(encode_line(message))
    assert _same(back, message)


@settings(max_examples=300, deadline=None)
@given(st.lists(messages, min_size=1, max_size=4), st.lists(st.integers(min_value=1, max_value=40), max_size=30))
def test_any_chunking_gives_the_same_messages(batch: list[tuple], cuts: list[int]) -> None:
    data = b"".join(encode_line(m) for m in batch)
    parser = Parser()
    out: list = []
    pos = 0
    for size in cuts:
        out += parser.feed(data[pos : pos + size])
        pos += size
    out += parser.feed(data[pos:])
    assert len(out) == len(batch)
    assert all(_same(a, b) for a, b in zip(out, batch, strict=True))


@settings(max_examples=200, deadline=None)
@given(messages)
def test_no_string_is_counted_and_symbols_are_written_as_read(message: tuple) -> None:
    text = dumps(message)
    for value in _atoms(message):
        if type(value) is str:
            assert dumps(value) == value
        elif type(value) is KString:
            written = dumps(value)
            assert written[0] == written[-1] == '"' and loads(written) == value
    assert loads(text) is not None


@settings(max_examples=300, deadline=None)
@given(any_text)
def test_any_symbol_is_written_so_that_it_reads_back_as_written(name: str) -> None:
    try:
        text = dumps(name)
    except SerializeError:
        assert "|" in name
        return
    assert loads(text) == text
    assert text == name or text == f"|{name}|"


def _atoms(value: object):
    if type(value) is tuple:
        for item in value:
            yield from _atoms(item)
    elif type(value) is Quote:
        yield from _atoms(value.value)
    else:
        yield value
