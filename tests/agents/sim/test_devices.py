"""The ``sim`` reader driver: a simulated object's reader, opened by spec like every other reader."""

from __future__ import annotations

from pathlib import Path

import pytest

from roomsense.agents.runtime import load_deployment
from roomsense.agents.runtime.devices import (
    DeviceContext,
    DeviceScope,
    ReaderDisconnected,
    ReaderSpecError,
    open_reader,
)
from roomsense.agents.sim.devices import SimCarpetReader
from roomsense.agents.sim.motion import SimulatedObject
from roomsense.protocol.deployment import Deployment, ObjectConfig, parse_deployment

from ...support.rooms import cart_room

ROOT = Path(__file__).resolve().parents[3]
STILL = '{ route = "static", waypoints = [[150.0, 90.0, 0.0]], miss = 0.0, neighbour = 0.0 }'


def still_cart() -> tuple[Deployment, ObjectConfig]:
    deployment = parse_deployment(cart_room(STILL))
    return deployment, deployment.object("cart")


def context(deployment: Deployment, obj: ObjectConfig, reader_id: str, scope: DeviceScope) -> DeviceContext:
    config = next(reader for reader in obj.readers if reader.id == reader_id)
    return DeviceContext(
        name=reader_id, deployment=deployment, owner=obj, config=config, carpet=obj.carpet, scope=scope
    )


def test_a_sim_reader_reads_what_its_reader_reads_on_the_scripted_motion() -> None:
    deployment, cart = still_cart()
    scope = DeviceScope()
    with open_reader("sim://", context(deployment, cart, "R1", scope)) as reader:
        assert isinstance(reader, SimCarpetReader) and reader.is_open
        [world] = scope.values()
        expected = SimulatedObject(deployment, cart).read("R1")
        read = reader.scan(0.1)
    assert read is not None and expected is not None
    assert (read.reader, read.cell) == ("R1", expected.cell), "the still cart's R1 reads the tag under it"
    assert isinstance(world, SimulatedObject) and reader.world is world
    assert (reader.stats.scans, reader.stats.frames_ok, reader.stats.no_tag) == (1, 1, 0)


def test_the_readers_of_one_object_share_one_simulated_object_per_scope() -> None:
    deployment, cart = still_cart()
    scope = DeviceScope()
    readers = [open_reader("sim://", context(deployment, cart, rid, scope)) for rid in ("R1", "R2", "R3", "R4")]
    other = open_reader("sim://", context(deployment, cart, "R1", DeviceScope()))
    assert len(scope.values()) == 1
    assert all(reader.world is readers[0].world for reader in readers)
    assert other.world is not readers[0].world, "another agent's scope has a world of its own"
    reads = [reader.scan(0.1) for reader in readers]
    assert [read.reader for read in reads if read is not None] == ["R1", "R2", "R3", "R4"]


def test_an_object_off_the_carpet_reads_nothing() -> None:
    deployment = parse_deployment(cart_room('{ route = "static", waypoints = [[-400.0, -400.0, 0.0]] }'))
    cart = deployment.object("cart")
    with open_reader("sim://", context(deployment, cart, "R2", DeviceScope())) as reader:
        assert reader.scan(0.1) is None
        assert (reader.stats.scans, reader.stats.no_tag) == (1, 1)


def test_close_and_reopen_behave_like_a_port() -> None:
    deployment, cart = still_cart()
    reader = open_reader("sim://", context(deployment, cart, "R1", DeviceScope()))
    reader.close()
    with pytest.raises(ReaderDisconnected, match="closed"):
        reader.scan(0.1)
    reader.reopen()
    assert reader.scan(0.1) is not None and reader.stats.reconnects == 1
    lazy = open_reader("sim://", context(deployment, cart, "R2", DeviceScope()), lazy=True)
    assert not lazy.is_open


def test_a_sim_reader_needs_its_object_and_no_port() -> None:
    deployment = load_deployment(ROOT / "deployments" / "smart-room")
    with pytest.raises(ReaderSpecError, match="R1: a sim reader reads a simulated object"):
        open_reader("sim://", DeviceContext(name="R1"))
    with pytest.raises(ReaderSpecError, match="R1: a sim reader reads a simulated object"):
        open_reader("sim://", DeviceContext(name="R1", deployment=deployment))
    stand = deployment.object("stand")
    with pytest.raises(ReaderSpecError, match="a sim reader has no port, got 'loop://'"):
        open_reader("sim:loop://", context(deployment, stand, "R1", DeviceScope()))
