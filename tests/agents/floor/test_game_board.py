"""The example game board: plain Zenoh subscriptions in, the board over HTTP with server-sent events out."""

from __future__ import annotations

import http.client
import importlib.util
import json
import threading
from collections.abc import Callable
from http.server import ThreadingHTTPServer
from pathlib import Path
from types import ModuleType

import zenoh

from roomsense.agents.floor.agent import find_floor
from roomsense.agents.floor.sim import FloorWorld
from roomsense.protocol.deployment import Deployment

from .floorkit import AMIRA, OMAR, running_floor

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "game_board.py"


def load_example() -> ModuleType:
    spec = importlib.util.spec_from_file_location("game_board_example", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def read_sse_until(response: http.client.HTTPResponse, wanted: str) -> dict[str, object]:
    while True:
        line = response.readline().decode()
        if not line:
            raise AssertionError("the event stream ended")
        if line.startswith("data: ") and wanted in line:
            return json.loads(line[6:])


def test_names_appear_on_their_tiles(fast_floor: Callable[..., Deployment], zenoh_client: zenoh.Session) -> None:
    game_board = load_example()
    deployment = fast_floor(error_rate=0.0)
    floor = find_floor(deployment)
    world = FloorWorld(floor.tiles, floor.columns)
    world.place(AMIRA, 4)
    world.place(OMAR, 6)
    board = game_board.Board(floor, game_board.player_names(deployment, floor, None))
    stop = threading.Event()
    server = ThreadingHTTPServer(("127.0.0.1", 0), game_board.make_handler(board, stop))
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        with (
            zenoh_client.declare_subscriber(deployment.keys.floor_occupancy(floor.id), board.on_occupancy),
            zenoh_client.declare_subscriber(deployment.keys.floor_events(floor.id), board.on_event),
            running_floor(deployment, world),
        ):
            connection = http.client.HTTPConnection("127.0.0.1", server.server_address[1], timeout=10)
            connection.request("GET", "/events")
            response = connection.getresponse()
            assert response.getheader("Content-Type") == "text/event-stream"
            state = read_sse_until(response, "Omar")
            assert state["names"] == {"4": ["Amira"], "6": ["Omar"]}
            assert state["columns"] == 3 and state["tiles"] == 6
            world.place(AMIRA, 5)
            state = read_sse_until(response, '"5": ["Amira"]')
            assert state["names"] == {"5": ["Amira"], "6": ["Omar"]}
            connection.close()
            page = http.client.HTTPConnection("127.0.0.1", server.server_address[1], timeout=10)
            page.request("GET", "/")
            assert b"EventSource" in page.getresponse().read()
        assert "Amira stepped on tile 5" in board.state()["recent"]
        assert "Omar" in board.render_text()
    finally:
        stop.set()
        server.shutdown()
        server.server_close()
