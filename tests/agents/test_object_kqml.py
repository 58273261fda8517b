"""``--kqml-report``: the object agent tells its events to a KQML peer over a real TCP socket."""

from __future__ import annotations

import socket
import threading
import time

from roomsense.agents.object.kqml_report import event_fact, parse_target
from roomsense.agents.object.runner import ObjectAgentOptions, run_object_agent
from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.messages import ObjectLifted, ObjectMoved, Pose, ReaderDown

from ..support.rooms import cart_room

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
    assert parse_target(":6200") == ("127.0.0.1", 6200)


def test_events_are_told_over_tcp(zenoh_endpoint: str) -> None:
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
    stop = threading.Event()
    options = ObjectAgentOptions(object_id="cart", kqml_report=f"127.0.0.1:{port}", zenoh={"connect": [zenoh_endpoint]})
    agent = threading.Thread(target=run_object_agent, args=(parse_deployment(DEPLOYMENT), options, stop), daemon=True)
    agent.start()
    deadline = time.monotonic() + 10
    while received.count(b"(pose cart") < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    stop.set()
    agent.join(10)
    done.set()
    server.close()
    text = bytes(received).decode()
    assert text.startswith("(register :name cart")
    tells = [line for line in text.splitlines() if line.startswith("(tell")]
    assert len(tells) >= 2, text
    assert all(":sender cart" in line and ":content (pose cart 119" in line for line in tells[:2]), tells
