"""The example game board's terminal view: plain Zenoh subscriptions in, the board with the children's names out.

(In the browser the board is the web app's floor view: tests/agents/web/test_floor_board.py.)"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import zenoh

from roomsense.agents.floor.agent import find_floor
from roomsense.agents.floor.sim import FloorWorld
from roomsense.protocol.deployment import Deployment

from ...support.waiting import eventually
from .floorkit import AMIRA, OMAR, running_floor

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "game_board.py"


def load_example() -> ModuleType:
    spec = importlib.util.spec_from_file_location("game_board_example", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_names_appear_on_their_tiles(fast_floor: Callable[..., Deployment], zenoh_client: zenoh.Session) -> None:
    game_board = load_example()
    deployment = fast_floor(error_rate=0.0)
    floor = find_floor(deployment)
    world = FloorWorld(floor.tiles, floor.columns)
    world.place(AMIRA, 4)
    world.place(OMAR, 6)
    board = game_board.Board(floor, game_board.player_names(deployment, floor, None))
    with (
        zenoh_client.declare_subscriber(deployment.keys.floor_occupancy(floor.id), board.on_occupancy),
        zenoh_client.declare_subscriber(deployment.keys.floor_events(floor.id), board.on_event),
        running_floor(deployment, world),
    ):
        assert eventually(lambda: board.state()["names"] == {"4": ["Amira"], "6": ["Omar"]}), board.state()
        assert board.state()["columns"] == 3 and board.state()["tiles"] == 6
        world.place(AMIRA, 5)
        assert eventually(lambda: board.state()["names"] == {"5": ["Amira"], "6": ["Omar"]}), board.state()
    assert "Amira stepped on tile 5" in board.state()["recent"]
    assert "Omar" in board.render_text()
