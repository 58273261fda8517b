"""``--kqml-report``: the object agent tells its events to a KQML peer over a real TCP socket."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest

from roomsense.agents.object.build import build_object_agent
from roomsense.agents.object.kqml_report import event_fact
from roomsense.agents.runtime import UsageError
from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.messages import ObjectLifted, ObjectMoved, Pose, ReaderDown

from ...support.rooms import cart_room

DEPLOYMENT = cart_room(
    '{ route = "static", waypoints = [[120.0, 90.0, 0.0]], miss = 0.0, neighbour = 0.0 }',
    scan_hz=20.0,
    placed_after_s=0.2,
)


def test_event_facts() -> None:
    pose = Pose(
        object="cart",
        seq=1,
        time=0.0,
        x=1.234,
        y=5.0,
        heading=None,
        sigma_xy=2.0,
        sigma_heading=None,
        readers=("R1",),
        estimator="rigid",
    )
    assert event_fact(ObjectMoved(object="cart", seq=2, time=0.0, pose=pose)) == ("pose", "cart", 1.23, 5.0, None, 2.0)
    assert event_fact(ObjectLifted(object="cart", seq=3, time=0.0, last=pose)) == ("lifted", "cart")
    assert event_fact(ReaderDown(object="cart", seq=4, time=0.0, reader="R1")) is None


def test_a_bad_target_is_a_usage_error_naming_the_flag() -> None:
    with pytest.raises(UsageError, match="--kqml-report 'nowhere' must be HOST:PORT"):
        build_object_agent(parse_deployment(DEPLOYMENT), "cart", kqml_report="nowhere")


def test_events_are_told_over_tcp(run_object: Callable[..., Any]) -> None:
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    received = bytearray()
    done = threading.Event()

    def serve() -> None:
        connection, _ = server.accept()
        with connection:
            connection.settimeout(0.2)
            while not done.is_set():
                try:
                    data = connection.recv(4096)
                except TimeoutError:
                    continue
                if not data:
                    return
                received.extend(data)

    threading.Thread(target=serve, daemon=True).start()
    # ":PORT" names a KQML agent on 127.0.0.1.
    agent = run_object(parse_deployment(DEPLOYMENT), kqml_report=f":{port}")
    deadline = time.monotonic() + 10
    while received.count(b"(pose cart") < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    told = agent.agent.reporter.told
    agent.stop()
    done.set()
    server.close()
    text = bytes(received).decode()
    assert text.startswith("(register :name cart")
    tells = [line for line in text.splitlines() if line.startswith("(tell")]
    assert len(tells) >= 2, text
    assert all(":sender cart" in line and ":content (pose cart 119" in line for line in tells[:2]), tells
    assert told >= 2
