"""TRIPS subscription patterns: matched as TRIPS's Facilitator matches them; the index finds what trying all finds."""

from __future__ import annotations

import random

import pytest

from roomsense.kqml.patterns import PatternIndex, compile_pattern, is_pattern, match
from roomsense.kqml.syntax import loads

CERNL = '(request :sender CERNL :reply-with CERNL123 :content (tag :text "Some text" :uttnum 42))'
ANNOTATE = (
    '(request :content (annotate (sequence (string-input "This is a sentence.\\nThis is another sentence\\n") '
    "one-sentence-per-line debug-output)))"
)


@pytest.mark.parametrize(
    ("pattern", "message", "matches"),
    [
        # TRIPS src/KQML/test_kqml.rb
        ("(request &key :content (tag . *))", CERNL, True),
        ("(request &key :content (annotate *))", ANNOTATE, True),
        # the facilitator manual's examples
        ("(tell . *)", "(tell :sender a :content (x))", True),
        ("(tell . *)", "(ask-one :content (x))", False),
        ("(tell &key :sender user-input)", "(tell :sender USER-INPUT :content (hi))", True),
        ("(tell &key :sender user-input)", "(tell :sender other :content (hi))", False),
        ("(tell &key :content (word . *))", "(tell :content (word hello :lex W::HELLO))", True),
        ("(tell &key :content (word . *))", "(tell :content (words hello))", False),
        ("(tell &key :content (word . *))", "(tell :sender a)", False),
        # without &key the list must be exactly that: the manual's warning
        ("(tell :content (word . *))", "(tell :sender a :content (word x))", False),
        ("(tell :content (word . *))", "(tell :content (word x))", True),
        # * is one element; . * the rest, however long; case is ignored outside strings
        ("(* &key :content (status *))", "(reply :content (STATUS ok))", True),
        ("(* &key :content (status *))", "(reply :content (status ok extra))", False),
        ('(tell &key :content (say "Hi"))', '(tell :content (say "Hi"))', True),
        ('(tell &key :content (say "Hi"))', '(tell :content (say "hi"))', False),
        ("(tell &key :content (n 42))", "(tell :content (n 42))", True),
        ("(tell &key :content (n 42))", '(tell :content (n "42"))', False),
        # TRIPS's MatchNothing: a non-* atom, an empty list, a non-symbol head, &key with . mixed
        ("tell", "(tell)", False),
        ("*", "(anything :at all)", True),
        ("()", "(tell)", False),
        ("((tell) . *)", "(tell)", False),
        ("(tell &key :content . *)", "(tell :content (x))", False),
    ],
)
def test_a_pattern_matches_as_trips_matches_it(pattern: str, message: str, matches: bool) -> None:
    compiled = compile_pattern(loads(pattern))
    assert compiled.matches(loads(message)) is matches
    assert match(loads(pattern), loads(message)) is matches


def test_sender_patterns_accept_a_group_holding_the_sender() -> None:
    groups = {("nlu", "parser-b")}
    compiled = compile_pattern(loads("(tell &key :sender nlu)"))
    in_group = lambda group, name: (group.lower(), name.lower()) in groups  # noqa: E731
    assert compiled.matches(loads("(tell :sender parser-b :content (x))"), in_group)
    assert not compiled.matches(loads("(tell :sender parser-a :content (x))"), in_group)


@pytest.mark.parametrize(
    ("content", "pattern"),
    [
        ("(tell &key :content (word . *))", True),
        ("(tell . *)", True),
        ("*", True),
        ("(request &key :content (start-module . *))", True),
        ("(ask-one &key :content (pose . *))", True),
        ("(ask-one :content (pose ?o ?x ?y ?h))", False),
        ("(ask-all :content (in-zone ?o zone-1))", False),
        ("(stream-all :content (pose ?o ?x ?y ?h))", False),
    ],
)
def test_a_subscribe_content_is_a_pattern_unless_it_is_a_kqml_ask(content: str, pattern: bool) -> None:
    assert is_pattern(loads(content), {"ask-if", "ask-one", "ask-all", "stream-all"}) is pattern


def test_the_index_finds_exactly_what_trying_every_pattern_finds() -> None:
    rng = random.Random(7)
    heads = ["word", "start-module", "status", "pose"]
    verbs = ["tell", "request", "reply", "*"]
    senders = ["a", "b", "grp"]
    specs = []
    for _ in range(300):
        verb, head, sender = rng.choice(verbs), rng.choice(heads), rng.choice(senders)
        specs.append(
            rng.choice(
                [
                    f"({verb} . *)",
                    f"({verb} &key :content ({head} . *))",
                    f"({verb} &key :sender {sender})",
                    f"({verb} &key :content ({head} *) :sender {sender})",
                    f"({verb} &key :content ({head} . *) :sender *)",
                    f"({verb} :content ({head} *))",
                    "*",
                ]
            )
        )
    index: PatternIndex[int] = PatternIndex()
    compiled = [compile_pattern(loads(spec)) for spec in specs]
    for i, pattern in enumerate(compiled):
        index.add(pattern, i)
    members = {("grp", "a")}

    def in_group(group: str, name: str) -> bool:
        return (group.lower(), name.lower()) in members

    def groups_of(name: str) -> list[str]:
        return [g for g, n in members if n == name.lower()]

    for _ in range(500):
        verb = rng.choice(verbs[:3])
        content = f"({rng.choice(heads)} {rng.choice(['x', '(y z)', ''])})"
        sender = rng.choice([*senders[:2], None])
        text = f"({verb}{f' :sender {sender}' if sender else ''} :content {content})"
        expr = loads(text)
        wanted = [i for i, p in enumerate(compiled) if p.matches(expr, in_group)]
        got = index.matching(
            expr, verb=verb, content=expr[-1], sender=sender, sender_groups=groups_of, in_group=in_group
        )
        assert sorted(got) == wanted, text
    assert index.remove(5) == 1 and len(index) == 299


def test_the_index_knows_who_holds_a_subscription() -> None:
    index: PatternIndex[str] = PatternIndex()
    a, b = "a", "b"
    index.add(compile_pattern(loads("(tell . *)")), a)
    index.add(compile_pattern(loads("(request . *)")), a)
    assert index.holds(a) and not index.holds(b)
    assert index.remove(a, loads("(tell . *)")) == 1 and index.holds(a)
    assert index.remove(a) == 1 and not index.holds(a) and len(index) == 0
