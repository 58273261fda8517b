"""The shared Zenoh session layer against a real in-process router."""

from __future__ import annotations

import json
import time
from functools import partial

import pytest
import zenoh

from roomsense.agents.runtime import (
    SessionError,
    decode_object_message,
    decode_sample,
    open_router,
    open_session,
    put_message,
    query_params,
    reply_json,
    router_config,
    stamp,
    zenoh_config,
)
from roomsense.protocol import codec
from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.errors import DecodeError
from roomsense.protocol.messages import ObjectEvent, Pose

from ...support.network import free_port
from ...support.waiting import eventually

wait_for = partial(eventually, timeout=5.0, interval=0.01)

DEPLOYMENT_TOML = """
site = "lab"
room = "r1"
[zenoh]
connect = ["tcp/127.0.0.1:1"]
router_listen = ["tcp/127.0.0.1:2"]
[zenoh.auth]
user = "alice"
password = "secret"
"""


def pose(seq: int = 1) -> Pose:
    return Pose(
        object="stand",
        seq=seq,
        time=1.0,
        x=10.0,
        y=20.0,
        heading=90.0,
        sigma_xy=1.0,
        sigma_heading=2.0,
        readers=("R1", "R2"),
        estimator="rigid",
    )


def test_config_follows_deployment_and_overrides_win() -> None:
    deployment = parse_deployment(DEPLOYMENT_TOML)
    conf = zenoh_config(deployment)
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1"]
    assert json.loads(conf.get_json("mode")) == "client"
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("transport/auth/usrpwd/user")) == "alice"
    conf = zenoh_config(deployment, mode="peer", connect=["tcp/127.0.0.1:3"], listen=["tcp/127.0.0.1:4"])
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:3"]
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:4"]
    router = router_config(deployment)
    assert json.loads(router.get_json("mode")) == "router"
    assert json.loads(router.get_json("listen/endpoints")) == ["tcp/127.0.0.1:2"]
    assert json.loads(router.get_json("connect/endpoints")) == []


def test_config_file_is_the_base(tmp_path) -> None:
    file = tmp_path / "zenoh.json5"
    file.write_text('{ mode: "peer", scouting: { multicast: { enabled: false } } }')
    conf = zenoh_config(config_file=str(file), connect=["tcp/127.0.0.1:9"])
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:9"]
    with pytest.raises(SessionError, match=r"missing\.json5"):
        zenoh_config(config_file=str(tmp_path / "missing.json5"))


def test_put_message_sets_encoding_and_timestamp(zenoh_endpoint: str) -> None:
    received: list[zenoh.Sample] = []
    with open_session(connect=[zenoh_endpoint]) as sub_session, open_session(connect=[zenoh_endpoint]) as pub_session:
        subscriber = sub_session.declare_subscriber("lab/r1/objects/*/pose", received.append)
        time.sleep(0.2)
        unix, hlc, timestamp = stamp(pub_session)
        assert abs(unix - time.time()) < 60
        assert hlc == str(timestamp) and "/" in hlc
        put_message(pub_session, "lab/r1/objects/stand/pose", pose(), timestamp=timestamp)
        publisher = pub_session.declare_publisher("lab/r1/objects/stand/pose")
        put_message(publisher, "", pose(2))
        assert wait_for(lambda: len(received) == 2)
        publisher.undeclare()
        subscriber.undeclare()
    first, second = received
    assert str(first.encoding) == "application/json;roomsense/pose"
    assert str(first.timestamp) == hlc
    assert json.loads(first.payload.to_bytes())["type"] == "pose"
    assert decode_sample(second, Pose).seq == 2


def test_decode_sample_names_the_key(zenoh_endpoint: str) -> None:
    received: list[zenoh.Sample] = []
    with open_session(connect=[zenoh_endpoint]) as session:
        subscriber = session.declare_subscriber("lab/r1/**", received.append)
        time.sleep(0.1)
        session.put("lab/r1/objects/x/events", b'{"type": "object-lifted", "object": "x", "seq": "one", "time": 1}')
        assert wait_for(lambda: received)
        subscriber.undeclare()
    with pytest.raises(DecodeError, match=r"lab/r1/objects/x/events.*\$\.seq"):
        decode_sample(received[0], ObjectEvent)


def test_queryable_reply_json_and_selector_params(zenoh_endpoint: str) -> None:
    seen: list[dict[str, str]] = []

    def on_query(query: zenoh.Query) -> None:
        seen.append(query_params(query))
        reply_json(query, "lab/r1/context/objects", {"objects": ["stand"], "last": pose()})

    with open_session(connect=[zenoh_endpoint]) as serving, open_session(connect=[zenoh_endpoint]) as asking:
        queryable = serving.declare_queryable("lab/r1/context/**", on_query)
        time.sleep(0.2)
        replies = list(asking.get("lab/r1/context/objects?since=4;_time=[now(-1h)..]", timeout=5))
        queryable.undeclare()
    assert seen == [{"since": "4", "_time": "[now(-1h)..]"}]
    assert len(replies) == 1 and replies[0].ok is not None
    body = json.loads(replies[0].ok.payload.to_bytes())
    assert str(replies[0].ok.encoding) == "application/json"
    assert body["objects"] == ["stand"] and body["last"]["type"] == "pose"
    assert query_params("a/b?x=1;y=2") == {"x": "1", "y": "2"}
    assert query_params("a/b?x=1&y=2;z=3") == {"x": "1", "y": "2", "z": "3"}


def test_decode_object_message_refuses_a_message_about_another_object() -> None:
    payload = codec.encode(pose())
    assert decode_object_message(payload, Pose, "json", "stand", "pose") == pose()
    with pytest.raises(DecodeError, match="pose of 'stand' published under object 'tv'"):
        decode_object_message(payload, Pose, "json", "tv", "pose")


def test_user_password_from_the_deployment(tmp_path) -> None:
    (tmp_path / "users.txt").write_text("alice:secret\n")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    room = f'site = "lab"\nroom = "r1"\n[zenoh]\nconnect = ["{endpoint}"]\nrouter_listen = ["{endpoint}"]\n'
    router_side = parse_deployment(room + '[zenoh.auth]\ndictionary_file = "users.txt"\n', root=str(tmp_path))
    good = parse_deployment(room + '[zenoh.auth]\nuser = "alice"\npassword = "secret"\n')
    bad = parse_deployment(room + '[zenoh.auth]\nuser = "alice"\npassword = "guess"\n')
    with open_router(router_side):
        with open_session(good) as session:
            assert str(session.zid())
        with pytest.raises(SessionError, match="cannot open zenoh session"):
            open_session(bad)
