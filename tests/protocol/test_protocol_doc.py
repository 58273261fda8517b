"""docs/protocol.md's JSON examples are real payloads: each decodes into its message and encodes back to its bytes."""

from __future__ import annotations

import json
import re
from typing import Any

import msgspec
import pytest

from roomsense.protocol import codec
from roomsense.protocol.messages import SCHEMAS, AnyMessage

from .conftest import ROOT

DOC = ROOT / "docs" / "protocol.md"
BLOCK = re.compile(r"```json\n(.*?)```", re.S)
STATE_REPLY = ("object", "pose", "seq", "oldest", "complete", "messages")
"""The keys of the object state queryable's reply, the one example that is not a message itself."""


def examples() -> list[str]:
    return BLOCK.findall(DOC.read_text())


def compact(text: str) -> bytes:
    """The example as the codec writes it: no whitespace between tokens, non-ASCII as it is."""
    return json.dumps(json.loads(text), separators=(",", ":"), ensure_ascii=False).encode()


def as_message(value: Any) -> Any:
    return codec.decode(json.dumps(value).encode(), AnyMessage)


def test_the_document_has_an_example_of_every_message() -> None:
    types: set[str] = set()
    for text in examples():
        example = json.loads(text)
        types.add(example.get("type"))
        types.update(message["type"] for message in example.get("messages", []))
    missing = {schema for schema in SCHEMAS.values() if schema not in ("tag-read", "scan")} - types
    assert not missing, f"no example for {sorted(missing)}"


@pytest.mark.parametrize("index", range(len(examples())))
def test_example_decodes_and_encodes_back_to_the_same_bytes(index: int) -> None:
    text = examples()[index]
    example = json.loads(text)
    if "type" in example:
        message = codec.decode(text.encode(), AnyMessage)
        assert SCHEMAS[type(message)] == example["type"]
        assert codec.encode(message) == compact(text)
        return
    assert tuple(example) == STATE_REPLY
    reply = dict(example, pose=as_message(example["pose"]), messages=[as_message(m) for m in example["messages"]])
    assert [SCHEMAS[type(m)] for m in reply["messages"]] == [m["type"] for m in example["messages"]]
    assert msgspec.json.encode(reply) == compact(text)


def test_a_stale_field_in_an_example_would_be_caught() -> None:
    text = examples()[0]
    stale = text.replace('"type": "pose",', '"type": "pose", "ghost": 1,')
    assert stale != text
    assert codec.encode(codec.decode(stale.encode(), AnyMessage)) != compact(stale)
