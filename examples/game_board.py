"""The E-Playground game board: the floor as a grid of tiles with the children's names on them.

It is a plain Zenoh application: it subscribes to ``<prefix>/floor/<floor>/occupancy``
and ``…/events`` and reads their JSON payloads, nothing else of roomsense is needed
on the wire. Names come from the student registry (SQLite) or the deployment.

    python examples/game_board.py --deployment deployments/e-playground           # browser, http://127.0.0.1:8765
    python examples/game_board.py --deployment deployments/e-playground --terminal

The browser page is served by the standard library's ``http.server`` and updated
live with server-sent events (``/events``); ``/state`` returns the board as JSON.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
from collections import deque
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import zenoh

from roomsense.agents.floor.agent import find_floor
from roomsense.agents.floor.registry import StudentRegistry, registry_path
from roomsense.agents.runtime import load_deployment, open_session, run_until_signal
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.floor.config import FloorConfig

log = logging.getLogger("game_board")
PAGE = Path(__file__).with_name("game_board.html")
KEEPALIVE_S = 15.0


class Board:
    """The board's state, rebuilt from each occupancy snapshot; readers wait for new versions."""

    def __init__(self, floor: FloorConfig, names: dict[str, str]) -> None:
        self.floor = floor
        self.names = names
        self.version = 0
        self.tiles: dict[int, list[str]] = {}
        self.seq = 0
        self.cycle_ms = 0.0
        self.errors = 0
        self.recent: deque[str] = deque(maxlen=8)
        self.bad_samples = 0
        self._changed = threading.Condition()

    # Zenoh callbacks: parse and swap state, nothing slow.
    def on_occupancy(self, sample: zenoh.Sample) -> None:
        try:
            snapshot = json.loads(sample.payload.to_bytes())
            tiles: dict[int, list[str]] = {}
            for entry in snapshot["tiles"]:
                tiles.setdefault(int(entry["tile"]), []).append(self.names.get(entry["player"], entry["player"]))
        except (ValueError, KeyError, TypeError):
            self.bad_samples += 1
            return
        with self._changed:
            self.tiles, self.seq = tiles, snapshot.get("seq", 0)
            self.cycle_ms, self.errors = snapshot.get("cycle_ms", 0.0), snapshot.get("errors", 0)
            self.version += 1
            self._changed.notify_all()

    def on_event(self, sample: zenoh.Sample) -> None:
        try:
            event = json.loads(sample.payload.to_bytes())
            who = self.names.get(event["object"], event["object"])
            verb = "stepped on" if event["type"] == "player-entered" else "left"
            line = f"{who} {verb} tile {event['tile']}"
        except (ValueError, KeyError, TypeError):
            self.bad_samples += 1
            return
        with self._changed:
            self.recent.appendleft(line)

    def state(self) -> dict[str, Any]:
        with self._changed:
            return {
                "floor": self.floor.id,
                "tiles": self.floor.tiles,
                "columns": self.floor.columns,
                "names": {str(tile): names for tile, names in sorted(self.tiles.items())},
                "seq": self.seq,
                "cycle_ms": self.cycle_ms,
                "errors": self.errors,
                "recent": list(self.recent),
                "version": self.version,
            }

    def wait_newer(self, version: int, timeout: float) -> bool:
        with self._changed:
            return self._changed.wait_for(lambda: self.version > version, timeout)

    def render_text(self) -> str:
        state = self.state()
        width = 14
        rows = []
        for row in range(self.floor.rows):
            cells = []
            for column in range(self.floor.columns):
                tile = row * self.floor.columns + column + 1
                if tile > self.floor.tiles:
                    break
                label = ", ".join(state["names"].get(str(tile), [])) or "·"
                cells.append(f"{tile:>2} {label[: width - 3]:<{width - 3}}")
            rows.append(" | ".join(cells))
        head = f"floor {state['floor']}  cycle {state['seq']}  {state['cycle_ms']:.1f} ms  errors {state['errors']}"
        return "\n".join([head, *rows, "", *state["recent"][:4]])


def make_handler(board: Board, stop: threading.Event) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, format: str, *args: Any) -> None:
            log.debug("%s %s", self.address_string(), format % args)

        def do_GET(self) -> None:
            if self.path in ("/", "/index.html"):
                self._send(HTTPStatus.OK, "text/html; charset=utf-8", PAGE.read_bytes())
            elif self.path == "/state":
                self._send(HTTPStatus.OK, "application/json", json.dumps(board.state()).encode())
            elif self.path == "/events":
                self._stream()
            else:
                self._send(HTTPStatus.NOT_FOUND, "text/plain", b"not found\n")

        def _send(self, status: HTTPStatus, kind: str, body: bytes) -> None:
            self.send_response(status)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def _stream(self) -> None:
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-cache")
            self.end_headers()
            version = -1
            try:
                while not stop.is_set():
                    if board.version > version or board.wait_newer(version, KEEPALIVE_S):
                        state = board.state()
                        version = state["version"]
                        self.wfile.write(f"data: {json.dumps(state)}\n\n".encode())
                    else:
                        self.wfile.write(b": keepalive\n\n")
                    self.wfile.flush()
            except (BrokenPipeError, ConnectionResetError):
                return

    return Handler


def player_names(deployment: Deployment, floor: FloorConfig, db: str | None) -> dict[str, str]:
    """Player id → name: the floor's students, updated from the registry (``db``, or the floor's) if it exists."""
    names = {student.id: student.name for student in floor.students}
    path = Path(db) if db else registry_path(deployment, floor)
    if path.exists():
        with StudentRegistry(path) as registry:
            names.update({student.id: student.name for student in registry.list()})
    return names


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--deployment", "-d", default="deployments/e-playground")
    parser.add_argument("--floor", "-f")
    parser.add_argument("--students-db", help="student registry (default: the floor's students_db)")
    parser.add_argument("--connect", "-e", action="append", help="zenoh endpoint (default: the deployment's)")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8765, help="HTTP port (0: any free one)")
    parser.add_argument("--terminal", action="store_true", help="draw the board in the terminal instead")
    parser.add_argument("--wait", type=float, default=60.0, help="wait up to S seconds for a router (default 60)")
    args = parser.parse_args(argv)

    deployment = load_deployment(args.deployment)
    floor = find_floor(deployment, args.floor)
    board = Board(floor, player_names(deployment, floor, args.students_db))
    stop = threading.Event()
    overrides = {"connect": args.connect} if args.connect else {}
    with open_session(
        deployment, wait_s=args.wait, announce=lambda text: print(text, flush=True), **overrides
    ) as session:
        occupancy = session.declare_subscriber(deployment.keys.floor_occupancy(floor.id), board.on_occupancy)
        events = session.declare_subscriber(deployment.keys.floor_events(floor.id), board.on_event)
        try:
            if args.terminal:
                drawer = threading.Thread(target=_draw, args=(board, stop), daemon=True)
                drawer.start()
                run_until_signal(stop)
            else:
                server = ThreadingHTTPServer((args.host, args.port), make_handler(board, stop))
                server.daemon_threads = True
                threading.Thread(target=server.serve_forever, daemon=True).start()
                print(f"game board on http://{args.host}:{server.server_address[1]}/ (Ctrl-C stops)", flush=True)
                run_until_signal(stop)
                server.shutdown()
                server.server_close()
        finally:
            stop.set()
            occupancy.undeclare()
            events.undeclare()
    return 0


def _say(text: str) -> None:
    print(text, flush=True)


def _draw(board: Board, stop: threading.Event) -> None:
    version = -1
    while not stop.is_set():
        if board.wait_newer(version, 1.0):
            version = board.version
            sys.stdout.write("\x1b[H\x1b[2J" + board.render_text() + "\n")
            sys.stdout.flush()
            stop.wait(0.2)


if __name__ == "__main__":
    sys.exit(main())
