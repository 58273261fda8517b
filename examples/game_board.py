"""The E-Playground game board: the floor as a grid of tiles with the children's names on them.

It is a plain Zenoh application: it subscribes to ``<prefix>/floor/<floor>/occupancy``
and ``…/events`` and reads their JSON payloads, nothing else of roomsense is needed
on the wire. Names come from the student registry (SQLite) or the deployment.

    python examples/game_board.py --deployment deployments/e-playground           # browser, http://127.0.0.1:8765/#floor
    python examples/game_board.py --deployment deployments/e-playground --terminal

In the browser the board is the floor view of the room's web app (``roomsense web``, docs/web.md:
the names, a summary per child, time travel); ``--terminal`` draws it here from the Zenoh samples.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
from collections import deque
from pathlib import Path
from typing import Any

import zenoh

from roomsense.agents.floor.agent import find_floor
from roomsense.agents.floor.registry import StudentRegistry, registry_path
from roomsense.agents.runtime import load_deployment, open_session, run_agents, run_until_signal
from roomsense.protocol.building import single_room_building
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.floor.config import FloorConfig

log = logging.getLogger("game_board")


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
    parser.add_argument("--port", type=int, default=8765, help="the web app's HTTP port (0: any free one)")
    parser.add_argument("--terminal", action="store_true", help="draw the board in the terminal instead")
    parser.add_argument("--wait", type=float, default=60.0, help="wait up to S seconds for a router (default 60)")
    args = parser.parse_args(argv)

    deployment = load_deployment(args.deployment)
    floor = find_floor(deployment, args.floor)
    overrides = {"connect": args.connect} if args.connect else {}
    if not args.terminal:  # the board is the web app's floor view
        from roomsense.agents.web import WebAgent  # the `web` extra (aiohttp)

        agent = WebAgent(
            deployment,
            single_room_building(deployment),
            single=True,
            host=args.host,
            port=args.port,
            agent_id="game-board",
        )
        print(f"game board on {agent.url}#floor (Ctrl-C stops)", flush=True)
        run_agents(agent, overrides={"wait_s": args.wait, **overrides})
        return 0
    board = Board(floor, player_names(deployment, floor, args.students_db))
    stop = threading.Event()
    with open_session(
        deployment, wait_s=args.wait, announce=lambda text: print(text, flush=True), **overrides
    ) as session:
        occupancy = session.declare_subscriber(deployment.keys.floor_occupancy(floor.id), board.on_occupancy)
        events = session.declare_subscriber(deployment.keys.floor_events(floor.id), board.on_event)
        try:
            drawer = threading.Thread(target=_draw, args=(board, stop), daemon=True)
            drawer.start()
            run_until_signal(stop)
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
