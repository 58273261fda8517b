"""The key scheme: one room's keys, and site-wide keys that match every room of a building."""

from __future__ import annotations

import pytest

from roomsense.protocol.errors import KeyExprError
from roomsense.protocol.keys import Keys, check_chunk


def test_a_rooms_keys_build_and_parse_its_own_keys_only() -> None:
    keys = Keys.of("lab", "hall")
    assert keys.object_pose("stand") == "lab/hall/objects/stand/pose"
    assert keys.agent("object", "stand") == "lab/hall/agents/object/stand"
    assert keys.object_stream("lab/hall/objects/stand/events") == ("stand", "events")
    assert keys.object_stream("lab/east/objects/stand/events") is None
    assert keys.object_stream("lab/hall/objects/stand/a/b") is None
    assert keys.room_of("lab/hall/context/events") == "hall" and keys.room_of("lab/east/x") is None
    assert keys.parse_agent_key("lab/hall/agents/terminal/t1") == ("terminal", "t1")
    with pytest.raises(KeyExprError, match="not under prefix 'lab/hall'"):
        keys.relative("lab/east/context/events")


def test_site_wide_keys_match_every_room_and_read_the_room_of_a_key() -> None:
    keys = Keys.site_wide("lab")
    assert keys.site_wide_scope and not Keys.of("lab", "hall").site_wide_scope
    assert keys.object_pose() == "lab/*/objects/*/pose"
    assert keys.history_queryable() == "lab/*/history/**"
    assert keys.object_stream("lab/east/objects/stand/pose") == ("stand", "pose")
    assert keys.object_stream("lab/east/context/events") is None
    assert keys.object_stream("other/east/objects/stand/pose") is None
    assert keys.room_of("lab/west/objects/stand/pose") == "west"
    assert keys.relative("lab/west/history/objects") == ["history", "objects"]
    assert keys.parse_agent_key("lab/west/agents/object/stand") == ("object", "stand")


@pytest.mark.parametrize("prefix", ["lab", "lab/**", "lab/a/b", "l*b/hall", "lab/ha ll"])
def test_a_prefix_is_site_and_room(prefix: str) -> None:
    with pytest.raises(KeyExprError):
        Keys(prefix)


def test_chunks_refuse_what_zenoh_reads_as_syntax() -> None:
    for bad in ("", "a/b", "a*", "a$b", "a?b", "a#b", "a b"):
        with pytest.raises(KeyExprError):
            check_chunk(bad, "id")
    assert check_chunk("board-1.a_b", "id") == "board-1.a_b"
