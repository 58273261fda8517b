"""Other KQML systems' test messages through our reader and writer, re-read by TRIPS's rules, pykqml, companionsKQML."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import pytest

from roomsense.kqml.syntax import KString, Quote, dumps, loads

from .material import CASES, TRIPS_ROUNDTRIP_ATOMS, Case
from .trips_reading import TripsReadError, tree_of, trips_read


def same(a: Any, b: Any) -> bool:
    """Equal values of equal kinds: a string is not a symbol, a tuple is not a list."""
    if isinstance(a, KString) != isinstance(b, KString):
        return False
    if type(a) is tuple or type(b) is tuple:
        return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, Quote):
        return isinstance(b, Quote) and a.mark == b.mark and same(a.value, b.value)
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b)
    return bool(a == b) and isinstance(a, str) == isinstance(b, str)


def backslashes_doubled(tree: Any) -> Any:
    """A tree as TRIPS's Python reader and pykqml read it: they keep an escaped backslash as two."""
    if isinstance(tree, list):
        return [backslashes_doubled(item) for item in tree]
    if "s" in tree:
        return {"s": tree["s"].replace("\\", "\\\\")}
    if "q" in tree:
        return {"q": tree["q"], "v": backslashes_doubled(tree["v"])}
    return tree


def reads_like_trips(text: str) -> bool:
    """Whether TRIPS's readers read ``text`` as we do: no ``;`` comments, no counted strings."""
    return ";" not in text and "#" not in text


IDS = [f"{case.origin}: {case.text[:40]}" for case in CASES]


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_our_reader_reads_it_as_its_system_means(case: Case) -> None:
    assert same(loads(case.text), case.reads_as)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_what_we_write_our_reader_reads_back_unchanged(case: Case) -> None:
    value = loads(case.text)
    written = dumps(value)
    assert same(loads(written), value)
    assert not re.search(r'(^|[\s(])#[0-9]+"', written), written  # strings go out quoted, never counted


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_trips_java_and_python_readers_read_what_we_write_as_we_read_it(case: Case) -> None:
    value = loads(case.text)
    written = dumps(value)
    assert trips_read(written) == tree_of(value)
    assert trips_read(written, python=True) == backslashes_doubled(tree_of(value))
    if reads_like_trips(case.text):
        # and as they read what the sender wrote
        assert trips_read(written) == trips_read(case.text)
        assert trips_read(written, python=True) == trips_read(case.text, python=True)


def test_where_trips_java_misreads_a_counted_string_what_we_write_is_read_right() -> None:
    (case,) = [c for c in CASES if c.origin == "trips ekb"]
    with pytest.raises(TripsReadError, match="expected whitespace"):
        trips_read(case.text)  # Java counts UTF-16 units: the emoji's two use up the count one short
    assert trips_read(dumps(loads(case.text)))[2][1] == {"s": "<ekb>\U0001f4a9</ekb>"}


@pytest.mark.parametrize(("text", "value"), TRIPS_ROUNDTRIP_ATOMS, ids=[t for t, _ in TRIPS_ROUNDTRIP_ATOMS])
def test_trips_roundtrip_atoms_come_back_as_written(text: str, value: Any) -> None:
    assert same(loads(text), value)
    assert dumps(loads(text)) == text


def test_pykqml_and_companionskqml_read_what_we_write_as_they_read_the_original(start_peer, tmp_path: Path) -> None:
    originals = [case.text for case in CASES]
    ours = [dumps(loads(text)) for text in originals]
    path = tmp_path / "messages.json"
    path.write_text(json.dumps(originals + ours))
    readings = start_peer("foreign_read.py", str(path)).read()
    assert len(readings) == 2 * len(CASES)
    for i, case in enumerate(CASES):
        original, written = readings[i], readings[len(CASES) + i]
        value = loads(case.text)
        for reader in ("pykqml", "companions"):
            got = written[reader]
            if "error" in original[reader] and case.text.startswith("(:"):
                assert "error" in got  # a list that is no performative: companionsKQML refuses both alike
                continue
            assert "error" not in got, (case.text, reader, got)
            if reads_like_trips(case.text):
                assert got == original[reader], (case.text, reader)
            if "|" not in ours[i] or " " not in ours[i].split("|", 2)[1]:
                # pykqml 1.3 splits a barred name at its spaces; everything else reads as we read it
                assert got == backslashes_doubled(tree_of(value)), (case.text, reader)
