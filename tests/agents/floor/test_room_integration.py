"""A child stepping over the floor, seen at a Zenoh subscriber, in the history store and over KQML.

The history store and the context agent (with its KQML facilitator) run as real
processes (`roomsense agent history`, `roomsense agent context`); the floor agent
runs here against a simulated master on a pty with the paper's 11 % wireless errors.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import threading
from pathlib import Path
from typing import Any

import pytest
import zenoh

from roomsense.agents.cli import main
from roomsense.agents.cli.floor import student_report
from roomsense.agents.floor.agent import find_floor
from roomsense.agents.floor.sim import FloorWorld
from roomsense.agents.runtime import load_deployment
from roomsense.kqml.client import KqmlClient
from roomsense.kqml.errors import KqmlError
from roomsense.protocol.messages import FloorEvent, PlayerEntered

from ...support.network import free_port
from ...support.waiting import wait_for
from .floorkit import AMIRA, Collector, roomsense_process, running_floor, stop_process

PATH = [1, 2, 5, 6, 3]


class KqmlWatcher(threading.Thread):
    """Subscribes to a KQML ask on its own event loop and records every answer (None: sorry)."""

    def __init__(self, port: int, pattern: str) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.pattern = pattern
        self.answers: list[Any] = []
        self.ready = threading.Event()
        self.failure: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop_event: asyncio.Event | None = None

    def run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # reported by the test, not lost in the thread
            self.failure = exc
            self.ready.set()

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop_event = asyncio.Event()
        for attempt in itertools.count():
            try:
                client = KqmlClient("127.0.0.1", self.port, name="floor-test", timeout=2.0)
                await client.connect()
                break
            except KqmlError:
                if attempt > 100:
                    raise
                await asyncio.sleep(0.1)
        try:
            subscription = await client.subscribe(self.pattern)

            async def pump() -> None:
                async for answer in subscription:
                    self.answers.append(answer)
                    self.ready.set()

            task = asyncio.create_task(pump())
            await self._stop_event.wait()
            task.cancel()
            await subscription.cancel()
        finally:
            await client.close()

    def stop(self) -> None:
        if self._loop is not None and self._stop_event is not None:
            self._loop.call_soon_threadsafe(self._stop_event.set)
        self.join(10)


def tiles_of(answers: list[Any]) -> list[int | None]:
    """The tile of each answer to ``(on-tile amira ?tile)``, consecutive repeats merged."""
    tiles = [None if a is None else int(str(a[2])) for a in answers]
    return [t for i, t in enumerate(tiles) if i == 0 or t != tiles[i - 1]]


def history_events(session: zenoh.Session, keys: Any, player: str) -> list[dict[str, Any]]:
    selector = keys.history("objects", player, "events") + "?stream=floor;_time=[now(-1h)..]"
    replies = [r.ok for r in session.get(selector, timeout=5) if r.ok is not None]
    return json.loads(replies[0].payload.to_bytes()) if replies else []


def test_steps_reach_subscribers_history_and_kqml(
    fast_floor_dir: Path, zenoh_client: zenoh.Session, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = fast_floor_dir
    deployment = load_deployment(folder)
    floor = find_floor(deployment)
    keys = deployment.keys
    kqml_port = free_port()
    history = roomsense_process(
        "agent", "history", "-d", str(folder), "--db", f"sqlite:///{tmp_path}/history.sqlite3", "--no-backfill"
    )
    context = roomsense_process("agent", "context", "-d", str(folder), "--kqml", f"127.0.0.1:{kqml_port}")
    watcher = KqmlWatcher(kqml_port, "(on-tile amira ?tile)")
    events = Collector(FloorEvent)
    world = FloorWorld(floor.tiles, floor.columns)
    try:

        def agents_up() -> bool:
            replies = zenoh_client.liveliness().get(keys.agent("*", "*"), timeout=1)
            kinds = {keys.parse_agent_key(str(r.ok.key_expr))[0] for r in replies if r.ok is not None}
            return {"history", "context"} <= kinds

        wait_for(agents_up, timeout=30, what="history and context agent processes")
        watcher.start()
        assert watcher.ready.wait(30), "no first KQML answer"
        assert watcher.failure is None, repr(watcher.failure)
        with (
            zenoh_client.declare_subscriber(keys.floor_events(floor.id), events),
            running_floor(deployment, world) as agent,
        ):
            for step, tile in enumerate(PATH):
                world.place(AMIRA, tile)
                wait_for(lambda n=2 * step + 1: len(events.snapshot()) >= n, what=f"the step to tile {tile}")
                wait_for(lambda t=tile: tiles_of(watcher.answers)[-1:] == [t], what=f"KQML seeing tile {tile}")
                cycles = agent.stats.cycles
                wait_for(lambda c=cycles: agent.stats.cycles >= c + 5, what="cycles on the tile")
            world.place(AMIRA, None)
            wait_for(lambda: len(events.snapshot()) >= 2 * len(PATH), what="leaving the floor")
            wait_for(lambda: tiles_of(watcher.answers)[-1:] == [None], what="KQML seeing the floor empty")
        expected = [("player-entered", PATH[0])]
        for before, after in itertools.pairwise(PATH):
            expected += [("player-left", before), ("player-entered", after)]
        expected.append(("player-left", PATH[-1]))

        zenoh_seen = [
            ("player-entered" if isinstance(e, PlayerEntered) else "player-left", e.tile) for e in events.snapshot()
        ]
        assert zenoh_seen == expected

        wait_for(lambda: len(history_events(zenoh_client, keys, "amira")) >= len(expected), what="the history store")
        stored = history_events(zenoh_client, keys, "amira")
        assert [(e["type"], e["tile"]) for e in stored] == expected
        assert [e["seq"] for e in stored] == [e.seq for e in events.snapshot()]

        report = student_report(zenoh_client, keys, "amira", "[now(-1h)..]", 5.0)
        assert report["tiles_visited"] == PATH
        assert report["steps"] == len(PATH)
        assert report["on_tile"] is None
        assert main(["floor", "students", "report", "amira", "-d", str(folder), "--json"]) == 0
        assert json.loads(capsys.readouterr().out) == report

        seen = tiles_of(watcher.answers)
        assert [t for t in seen if t is not None] == PATH
        assert seen[-1] is None
    finally:
        watcher.stop()
        assert stop_process(context) == 0
        assert stop_process(history) == 0
