"""A real RDM6300 driver on a pty whose device goes away and comes back, next to three simulated readers."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from roomsense.agents.readers.simdevice import Rdm6300Device, SimTag
from roomsense.agents.runtime import decode_sample, open_session
from roomsense.agents.runtime.devices.transport import PtyTransport
from roomsense.agents.sim.motion import SimulatedObject
from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.geometry import nearest_tag
from roomsense.protocol.messages import ObjectEvent, Pose, ReaderDown, ReaderUp

from ...support.rooms import cart_room
from ...support.waiting import eventually

UID = "0A1B2C3D4E"

BASE = cart_room(
    '{ route = "static", waypoints = [[120.0, 90.0, 0.0]], miss = 0.0, neighbour = 0.0 }',
    scan_hz=20.0,
    placed_after_s=0.3,
    reopen_min_s=0.05,
    reopen_max_s=0.4,
)


def deployment_with_r1_tag():
    """The deployment plus a tag map entry: the tag under R1 of the still cart has UID ``UID``."""
    plain = parse_deployment(BASE)
    cart = plain.object("cart")
    simulated = SimulatedObject(plain, cart)
    x, y = simulated.reader_position("R1", simulated.pose())
    cell, _distance = nearest_tag(plain.carpet("main"), x, y)
    tags = f'[[tags]]\nuid = "{UID}"\ncell = [{cell.m}, {cell.n}, {cell.x}, {cell.y}]\ncarpet = "main"\n'
    return parse_deployment(BASE + tags)


@pytest.fixture
def device(tmp_path: Path) -> Iterator[Rdm6300Device]:
    rdm = Rdm6300Device(PtyTransport(tmp_path / "R1"), interval=0.01, seed=3)
    rdm.show(SimTag(UID))
    rdm.start()
    yield rdm
    rdm.stop()


def test_reader_down_and_up_while_the_others_keep_the_pose(
    zenoh_endpoint: str, device: Rdm6300Device, run_object: Callable[..., Any]
) -> None:
    deployment = deployment_with_r1_tag()
    log: list[object] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        kind = Pose if str(sample.key_expr).endswith("/pose") else ObjectEvent
        with lock:
            log.append(decode_sample(sample, kind))

    def after(predicate_type: type, reader: str) -> int | None:
        with lock:
            for index, message in enumerate(log):
                if isinstance(message, predicate_type) and message.reader == reader:
                    return index
        return None

    def poses_since(index: int) -> list[Pose]:
        with lock:
            return [m for m in log[index + 1 :] if isinstance(m, Pose)]

    with open_session(connect=[zenoh_endpoint]) as session:
        subscriber = session.declare_subscriber("lab/test/objects/cart/*", on_sample)
        time.sleep(0.2)
        agent = run_object(deployment, readers={"R1": f"rdm6300://{device.url}"}, keepalive_s=0.1)
        try:
            assert eventually(lambda: any(isinstance(m, Pose) and "R1" in m.readers for m in list(log)))

            device.stop()
            assert eventually(lambda: after(ReaderDown, "R1") is not None)
            down_at = after(ReaderDown, "R1")
            assert down_at is not None
            assert eventually(lambda: len(poses_since(down_at)) >= 3), "poses go on from the other three readers"
            assert all(p.readers == ("R2", "R3", "R4") for p in poses_since(down_at)[:3])

            device.start()
            assert eventually(lambda: after(ReaderUp, "R1") is not None)
            up_at = after(ReaderUp, "R1")
            assert up_at is not None and up_at > down_at
            assert eventually(lambda: any("R1" in p.readers for p in poses_since(up_at)))
        finally:
            agent.stop()
            subscriber.undeclare()
    with lock:
        seqs = [m.seq for m in log]
        down = next(m for m in log if isinstance(m, ReaderDown))
    assert seqs == sorted(seqs)
    assert device.url in down.reason, down.reason
