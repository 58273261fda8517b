"""Fixtures of the building's tests: a building router and two room routers linked to it, and objects that walk.

Every router listens on a loopback address of its own (127.0.1.1 the building, 127.0.2.1 and 127.0.3.1
the rooms), standing in for three hosts. The room ``attic`` has a router in the deployment that nobody
starts: an empty room the building still lists.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from roomsense.agents.runtime import open_router
from roomsense.agents.runtime.deployment import load_building
from roomsense.protocol.building import Building

from ...support.network import free_port
from ...support.rooms import write_deployment
from ...support.waiting import wait_for
from .house import House, building_text


@pytest.fixture
def building_dir(tmp_path: Path) -> Path:
    ports = [free_port() for _ in range(4)]
    return write_deployment(tmp_path / "building", building_text(*ports))


@pytest.fixture
def routers(building_dir: Path) -> Iterator[Building]:
    """The building router and the routers of east and west, each room's linked to the building's."""
    building = load_building(building_dir)
    with open_router(building.site_view()), open_router(building.room("east")), open_router(building.room("west")):
        yield building


@pytest.fixture
def house(building_dir: Path, routers: Building) -> Iterator[House]:
    made = House(building_dir, routers)
    yield made
    for agent in reversed(made.agents):
        agent.close()
    for walker in made.walkers:
        walker.close()
    for carrier in made.carriers:
        carrier.close()
    for session in reversed(made.opened):
        session.close()


@pytest.fixture
def wait() -> Callable[..., object]:
    return wait_for
