"""An object agent built from the deployment: readers opened by spec, one simulated object per object, errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from roomsense.agents.object.build import build_object_agent
from roomsense.agents.object.errors import ObjectAgentError
from roomsense.agents.runtime import AgentError, open_session
from roomsense.agents.runtime.devices import ReaderSpecError
from roomsense.agents.sim.devices import SimCarpetReader
from roomsense.agents.sim.motion import SimulatedObject
from roomsense.protocol.deployment import parse_deployment

from ...support.rooms import cart_room

STILL = '{ route = "static", waypoints = [[120.0, 90.0, 0.0]], miss = 0.0, neighbour = 0.0 }'


def test_sim_readers_share_one_simulated_object_closed_with_the_agent(zenoh_endpoint: str) -> None:
    deployment = parse_deployment(cart_room(STILL))
    agent = build_object_agent(deployment, "cart")
    pool = agent.readers
    assert pool is not None and pool.scope is not None
    [world] = pool.scope.values()
    assert isinstance(world, SimulatedObject) and world.object.id == "cart"
    drivers = pool.drivers
    assert list(drivers) == ["R1", "R2", "R3", "R4"]
    assert all(isinstance(driver, SimCarpetReader) and driver.world is world for driver in drivers.values())
    reads = pool.cycle(0.5).reads
    assert sorted(read.reader for read in reads) == ["R1", "R2", "R3", "R4"]
    with open_session(deployment, connect=[zenoh_endpoint]) as session:
        agent.start(session)
        agent.close()
    assert pool.scope.values() == [], "the agent's end closes the scope its readers shared"
    assert not any(driver.is_open for driver in drivers.values() if isinstance(driver, SimCarpetReader))


def test_describe_names_the_readers_and_those_not_open_yet(tmp_path: Path) -> None:
    missing = tmp_path / "ttyUSB7"
    agent = build_object_agent(parse_deployment(cart_room(STILL)), "cart", readers={"R1": f"rdm6300://{missing}"})
    try:
        text = agent.describe()
    finally:
        assert agent.readers is not None
        agent.readers.close()
    assert text.startswith(f"object agent cart on lab/test, readers R1 (rdm6300://{missing}), R2 (sim://), ")
    assert f"; not open yet: R1 (reader R1: cannot open '{missing}'" in text


@pytest.mark.parametrize(
    ("options", "error", "words"),
    [
        ({"estimator": "median"}, ObjectAgentError, "unknown estimator 'median' for object 'cart'"),
        ({"readers": {"R9": "sim://"}}, ObjectAgentError, r"object 'cart' has no reader R9 \(its readers: R1, R2"),
        ({"readers": {"R1": "/dev/ttyUSB0"}}, ReaderSpecError, "reader spec '/dev/ttyUSB0' is not '<driver>:"),
        ({"readers": {"R1": "acme:///dev/ttyUSB0"}}, ReaderSpecError, "unknown reader driver 'acme'"),
        ({"readers": {"R1": "sim:loop://"}}, ReaderSpecError, "a sim reader has no port"),
        ({"fmt": "xml"}, ObjectAgentError, "payload format 'xml' is not one of json, msgpack"),
    ],
)
def test_a_bad_setup_raises_an_agent_error(options: dict[str, object], error: type, words: str) -> None:
    with pytest.raises(error, match=words) as info:
        build_object_agent(parse_deployment(cart_room(STILL)), "cart", **options)  # type: ignore[arg-type]
    assert isinstance(info.value, AgentError)


def test_a_scan_rate_of_zero_is_refused() -> None:
    with pytest.raises(ObjectAgentError, match=r"agent\.scan_hz must be > 0"):
        build_object_agent(parse_deployment(cart_room(STILL, scan_hz=0.0)), "cart")
