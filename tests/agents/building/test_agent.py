"""The building's context over real routers: a building router, two room routers linked to it, real sessions."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from roomsense.agents.building.agent import BuildingContextAgent
from roomsense.agents.runtime import put_message, stamp
from roomsense.protocol.messages import ZoneEntered

from ...support.replies import get_json
from .house import House


def placed(agent: BuildingContextAgent, object_id: str, room: str) -> bool:
    with agent.lock:
        obj = agent.state.objects.get(object_id)
        return obj is not None and obj.room == room and obj.pose is not None


def test_objects_rooms_and_where_across_rooms(house: House, wait: Callable[..., Any]) -> None:
    agent = house.agent()
    stand, tv = house.carrier("stand", "east"), house.carrier("tv", "west")
    stand.pose("east", 100.0, 50.0, 90.0)
    tv.pose("west", 300.0, 40.0, None)
    wait(lambda: placed(agent, "stand", "east") and placed(agent, "tv", "west"), 20.0, "both objects placed")

    app = house.session("east")  # a plain client of one room's router asks the building's keys
    house.reaches(app, agent)
    objects = get_json(app, "lab/building/context/objects", check_encoding=True)
    assert [(o["id"], o["room"], o["alive"], o["pose"]["x"], o["pose"]["room"]) for o in objects] == [
        ("stand", "east", True, 100.0, "east"),
        ("tv", "west", True, 300.0, "west"),
    ]
    assert objects[1]["pose"]["heading"] is None and objects[0]["tokens"] == ["east"]
    assert get_json(app, "lab/building/context/rooms") == {"east": ["stand"], "west": ["tv"], "attic": []}
    assert get_json(app, "lab/building/context/rooms/attic") == {"room": "attic", "objects": []}
    assert [o["id"] for o in get_json(app, "lab/building/context/objects?room=west")] == ["tv"]
    where = get_json(app, "lab/building/context/where?object=tv")
    assert (where["object"], where["room"], where["alive"], where["pose"]["x"]) == ("tv", "west", True, 300.0)
    assert get_json(app, "lab/building/context/objects/stand")["room"] == "east"

    unknown = get_json(app, "lab/building/context/where?object=lamp")["error-reply"]["error"]
    assert unknown == "unknown object 'lamp': the building knows no object of that id (known: stand, tv)"
    assert "parameter object is missing" in get_json(app, "lab/building/context/where")["error-reply"]["error"]
    assert "unknown room 'cellar'" in get_json(app, "lab/building/context/rooms/cellar")["error-reply"]["error"]
    bad_key = get_json(app, "lab/building/context/colours")["error-reply"]["error"]
    assert bad_key.startswith("unknown building context key 'colours' (known: objects,")
    stats = get_json(app, "lab/building/context/stats")
    assert stats["objects"] == 2 and stats["rooms"] == 3 and stats["garbage"] == {}


def test_a_handover_changes_the_room_once_and_a_late_pose_does_not_move_it_back(
    house: House, wait: Callable[..., Any]
) -> None:
    agent = house.agent()
    listener = house.session("west")  # the building's events reach a client of another router
    events: list[dict[str, Any]] = []
    subscriber = listener.declare_subscriber(
        "lab/building/context/events", lambda s: events.append(json.loads(s.payload.to_bytes()))
    )
    try:
        house.reaches(listener, agent)
        cart = house.carrier("cart", "east")
        cart.pose("east", 100.0, 100.0)
        late = cart.pose("east", 110.0, 100.0)
        wait(lambda: placed(agent, "cart", "east"), 20.0, "the cart in east")

        cart.enter("west")  # the token comes first: no pose in west yet, so the cart stays in east
        wait(lambda: "west" in agent.state.objects["cart"].tokens, 20.0, "the cart's token in west")
        assert agent.query(["where"], {"object": "cart"})["room"] == "east"

        first = cart.pose("west", 520.0, 100.0)  # its first pose in west: the handover
        wait(lambda: placed(agent, "cart", "west"), 20.0, "the cart in west")
        cart.leave("east")
        wait(lambda: agent.state.objects["cart"].tokens == {"west"}, 20.0, "the east token gone")
        wait(lambda: events, 20.0, "the building's event")
        assert len(events) == 1
        event = events[0]
        assert (event["type"], event["object"], event["from_room"], event["room"]) == (
            "object-changed-room",
            "cart",
            "east",
            "west",
        )
        assert event["seq"] > 0 and event["hlc"]

        cart.pose("east", late.x, late.y, seq=late.seq)  # an old pose from east, arriving late
        cart.pose("east", 120.0, 100.0)  # a newer sample under east, where the cart has no token any more
        wait(lambda: agent.state.late_poses >= 1 and agent.state.strays >= 1, 20.0, "the late and the stray pose")
        where = agent.query(["where"], {"object": "cart"})
        assert where["room"] == "west" and where["alive"] is True
        assert agent.query(["rooms"], {}) == {"east": [], "west": ["cart"], "attic": []}

        cart.pose("west", 530.0, 100.0)
        wait(lambda: agent.state.objects["cart"].pose.x == 530.0, 20.0, "the next pose in west")
        assert len(events) == 1 and agent.published == 1
        assert agent.query(["where"], {"object": "cart"})["pose"].seq == first.seq + 2
    finally:
        subscriber.undeclare()


def test_an_object_whose_tokens_all_went_is_lost_and_left_out_of_its_room(
    house: House, wait: Callable[..., Any]
) -> None:
    agent = house.agent()
    stand = house.carrier("stand", "east")
    stand.pose("east", 100.0, 50.0)
    wait(lambda: placed(agent, "stand", "east"), 20.0, "the stand in east")
    stand.leave("east")
    wait(lambda: agent.state.objects["stand"].alive is False, 20.0, "the stand lost")
    view = agent.query(["objects", "stand"], {})
    assert (view["room"], view["alive"], view["pose"].x) == ("east", False, 100.0)  # where it was last
    assert agent.query(["rooms"], {})["east"] == []


def test_a_second_session_speaking_for_an_object_is_refused(house: House, wait: Callable[..., Any]) -> None:
    agent = house.agent()
    stand = house.carrier("stand", "east")
    stand.pose("east", 100.0, 50.0)
    wait(lambda: placed(agent, "stand", "east"), 20.0, "the stand in east")
    intruder = house.carrier("stand", "west")  # another session, its own token in west and a pose there
    intruder.pose("west", 500.0, 50.0)
    wait(lambda: agent.garbage.by_reason.get("spoofed"), 20.0, "the intruder refused")
    where = agent.query(["where"], {"object": "stand"})
    assert where["room"] == "east" and where["pose"].x == 100.0
    stats = agent.query(["stats"], {})
    assert stats["refused"]["spoofed"]["keys"] == {"lab/west/objects/stand/pose": 1}
    assert list(stats["conflicts"]) == ["stand"]


def test_room_events_are_counted_and_garbage_refused(house: House, wait: Callable[..., Any]) -> None:
    agent = house.agent()
    probe = house.session("west")
    house.reaches(probe, agent)
    now, hlc, timestamp = stamp(probe)
    entered = ZoneEntered(object="tv", seq=int(now * 1000), time=now, zone="stage", hlc=hlc)
    put_message(probe, "lab/west/context/events", entered, timestamp=timestamp)  # as west's context says it
    probe.put("lab/cellar/objects/stand/pose", b"{}")  # no room of the building
    probe.put("lab/west/objects/tv/pose", b"not json")
    tv = house.carrier("tv", "west")
    tv.pose("west", 5000.0, 50.0)  # outside every room of the building (their zones, and 1 m around)
    wait(lambda: agent.garbage.total >= 3 and agent.query(["stats"], {})["room_events"], 20.0, "all four taken")
    stats = agent.query(["stats"], {})
    assert stats["room_events"] == {"west": {"zone-entered": 1}}
    refused = stats["refused"]
    assert refused["unexpected key"]["keys"] == {"lab/cellar/objects/stand/pose": 1}
    assert refused["undecodable payload"]["keys"] == {"lab/west/objects/tv/pose": 1}
    assert refused["out of bounds"]["keys"] == {"lab/west/objects/tv/pose": 1}
    assert sum(reason["count"] for reason in refused.values()) == 3
    assert "tv" not in agent.state or agent.state.objects["tv"].pose is None


def test_at_start_it_rebuilds_from_the_live_tokens_and_states_silently(house: House, wait: Callable[..., Any]) -> None:
    stand, tv = house.carrier("stand", "east"), house.carrier("tv", "west")
    stand.pose("east", 100.0, 50.0, 45.0)
    tv.pose("west", 300.0, 40.0)
    cart = house.walker("cart")  # a real object agent, handed over from east to west before the building starts
    cart.place("east", 150.0, 50.0)
    cart.place("west", 450.0, 50.0)
    probe = house.session()
    for token in ("lab/east/agents/object/stand", "lab/west/agents/object/tv", "lab/west/agents/object/cart"):
        house.sees(probe, token)
    agent = house.agent()
    stop = threading.Event()
    loop = threading.Thread(target=agent.run, args=(stop,))
    loop.start()
    try:
        rebuilt = ("stand", "east"), ("tv", "west"), ("cart", "west")
        wait(lambda: all(placed(agent, o, r) for o, r in rebuilt), 20.0, "the rebuild")
        assert agent.query(["rooms"], {}) == {"east": ["stand"], "west": ["cart", "tv"], "attic": []}
        assert agent.query(["where"], {"object": "cart"})["pose"].x == 450.0
        assert agent.query(["where"], {"object": "stand"})["pose"].heading == 45.0
        assert agent.published == 0 and agent.garbage.total == 0
        assert agent.admission.sources.source_of("stand") == str(stand.session.zid())
    finally:
        stop.set()
        loop.join(10.0)


def test_describe_names_the_rooms_and_keys(house: House) -> None:
    agent = house.agent(kqml_address=("127.0.0.1", 6210))
    assert agent.describe() == (
        "building context agent main on lab/building, following rooms east, west, attic (lab/*/…): queries on"
        " lab/building/context/**, events on lab/building/context/events, KQML on 127.0.0.1:6210"
    )
    assert agent.token_key == "lab/building/agents/building/main"
    assert isinstance(agent.session, zenoh.Session)


def test_a_real_object_agent_walking_from_east_to_west(house: House, wait: Callable[..., Any]) -> None:
    agent = house.agent()
    listener = house.session("west")
    events: list[dict[str, Any]] = []
    subscriber = listener.declare_subscriber(
        "lab/building/context/events", lambda s: events.append(json.loads(s.payload.to_bytes()))
    )
    alive: list[bool | None] = []
    agent.watch(lambda _changed: alive.append(agent.state.objects["cart"].alive) if "cart" in agent.state else None)
    try:
        house.reaches(listener, agent)
        cart = house.walker("cart")
        cart.place("east", 100.0, 100.0)
        wait(lambda: placed(agent, "cart", "east"), 20.0, "the cart in east")
        cart.place("west", 520.0, 100.0)  # on west's carpet: the agent hands the cart over
        wait(lambda: placed(agent, "cart", "west") and events, 20.0, "the cart in west")
        wait(lambda: agent.state.objects["cart"].tokens == {"west"}, 20.0, "the token only in west")
        assert [(e["type"], e["from_room"], e["room"]) for e in events] == [("object-changed-room", "east", "west")]
        where = agent.query(["where"], {"object": "cart"})
        assert (where["room"], where["pose"].x, where["pose"].room) == ("west", 520.0, "west")
        assert agent.state.objects["cart"].last_event in ("object-entering", "object-appeared", "object-moved")
        assert False not in alive  # the agent dropped its east token before declaring west's: never lost
        assert agent.garbage.total == 0, agent.garbage.snapshot()
    finally:
        subscriber.undeclare()
