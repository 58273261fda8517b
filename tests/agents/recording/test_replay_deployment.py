"""The replay room of deployments/smart-room/recordings/replay is the smart room under another name."""

from __future__ import annotations

import msgspec

from roomsense.agents.runtime import load_deployment

from .conftest import SMART_ROOM


def test_the_replay_room_has_the_smart_rooms_layout_and_a_prefix_and_kqml_port_of_its_own() -> None:
    live = load_deployment(SMART_ROOM)
    replay = load_deployment(SMART_ROOM / "recordings" / "replay")
    assert replay.keys.prefix == "lab/replay" and replay.zenoh.connect == live.zenoh.connect
    assert replay.kqml.port != live.kqml.port
    assert replay.carpets == live.carpets and replay.zones == live.zones
    assert replay.context == live.context and replay.agent == live.agent and replay.validation == live.validation
    assert [msgspec.structs.replace(o, motion=None) for o in live.objects] == list(replay.objects)
