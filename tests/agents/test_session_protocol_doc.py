"""docs/protocol.md's JSON examples are real payloads: each decodes into its schema and names no stale field."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import msgspec
import pytest

from roomsense.agents.cli.watch import AnyMessage
from roomsense.protocol import codec
from roomsense.protocol.messages import SCHEMAS

DOC = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"
BLOCK = re.compile(r"```json\n(.*?)```", re.S)
CLASSES = {schema: cls for cls, schema in SCHEMAS.items()}


def examples() -> list[Any]:
    return [json.loads(block) for block in BLOCK.findall(DOC.read_text())]


def check_fields(value: dict[str, Any], where: str) -> None:
    cls = CLASSES[value["type"]]
    fields = set(cls.__struct_fields__) | {"type"}
    stale = set(value) - fields
    assert not stale, f"{where}: {value['type']} has no field(s) {sorted(stale)}"
    for name, inner in value.items():
        if isinstance(inner, dict) and "type" in inner:
            check_fields(inner, f"{where}.{name}")


def test_the_document_has_examples_of_every_event_and_message() -> None:
    types = set()
    for example in examples():
        types.add(example.get("type"))
        types.update(m["type"] for m in example.get("messages", []))
    assert {"pose", "tag-list", "location-estimate", "occupancy"} <= types
    missing = {SCHEMAS[cls] for cls in SCHEMAS if SCHEMAS[cls] not in ("tag-read", "scan")} - types
    assert not missing, f"no example for {sorted(missing)}"


@pytest.mark.parametrize("index", range(len(examples())))
def test_example_decodes(index: int) -> None:
    example = examples()[index]
    payloads = [example] if "type" in example else example["messages"]
    if "type" not in example:
        assert set(example) == {"object", "pose", "seq", "oldest", "complete", "messages"}
        payloads = [example["pose"], *payloads]
    for payload in payloads:
        message = codec.decode(json.dumps(payload).encode(), AnyMessage)
        assert SCHEMAS[type(message)] == payload["type"]
        check_fields(payload, f"example {index}")
        roundtrip = msgspec.json.decode(codec.encode(message))
        assert {k: roundtrip[k] for k in payload} == payload
