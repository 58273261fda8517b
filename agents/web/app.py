"""The aiohttp application: the page and its files, ``/api/*`` (JSON) and ``/ws`` (live updates).

==========================  =================================================================
route                       what
==========================  =================================================================
``GET /``                   the single-page app (``static/index.html``)
``GET /static/…``           its script and style sheet
``GET /api/scene``          the rooms to scale (:mod:`.scene`), context settings, floors' students
``GET /api/now``            every room's ``context/objects``, the live agents, the router
``GET /api/span``           the first and last time the history holds
``GET /api/at?t=``          where every object was at ``t`` (``history/…/at``), who stood on each tile, the feed then
``GET /api/trajectory``     ``object=``, ``seconds=`` (300): one object's last minutes
``GET /api/replay``         ``from=``, ``to=``: every object's trajectory, the floor and context events between
``GET /ws``                 ``hello``, then ``live`` batches of messages and ``status`` twice a second
==========================  =================================================================

A question that fails answers ``{"error": "<what, where, and what to do>"}`` with a 4xx/5xx status.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import socket
import threading
import time
from collections.abc import Awaitable, Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec
from aiohttp import WSMsgType, web

from . import queries
from .hub import Client
from .names import students
from .scene import scene

if TYPE_CHECKING:
    from .agent import WebAgent

log = logging.getLogger(__name__)

STATIC = Path(__file__).with_name("static")
STATUS_EVERY_S = 0.5
FLOOR_LOOKBACK_S = 600.0
"""How far before a moment the floor's events are read to know who stood where then."""
FEED_LOOKBACK_S = 600.0
"""How far before a moment the room's context events are read for the feed of that moment."""
FEED_EVENTS = 50
MAX_REPLAY_S = 3600.0
SCENE_FRESH_S = 30.0
"""How long a scene is served before it is made again (the student registry may have changed)."""

_encoder = msgspec.json.Encoder()
Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]


class BadRequest(Exception):
    """A parameter of the page's request is wrong; the text says which and how."""


def _json(value: Any, status: int = 200) -> web.Response:
    return web.Response(body=_encoder.encode(value), status=status, content_type="application/json")


@web.middleware
async def _errors(request: web.Request, handler: Handler) -> web.StreamResponse:
    try:
        return await handler(request)
    except BadRequest as exc:
        return _json({"error": f"{request.path}: {exc}"}, 400)
    except queries.Unanswered as exc:
        return _json({"error": str(exc)}, 504)


def _number(request: web.Request, name: str, default: float | None = None) -> float:
    text = request.query.get(name)
    if text is None or text == "":
        if default is None:
            raise BadRequest(f"parameter {name}= is missing (Unix seconds)")
        return default
    try:
        value = float(text)
    except ValueError:
        raise BadRequest(f"parameter {name}={text!r} is not a number (Unix seconds)") from None
    if not math.isfinite(value):
        raise BadRequest(f"parameter {name}={text!r} is not a finite number")
    return value


class WebApp:
    """The routes of one :class:`~.agent.WebAgent`, served on its bound socket until its stop."""

    def __init__(self, agent: WebAgent) -> None:
        self.agent = agent
        self.executor = ThreadPoolExecutor(max_workers=8, thread_name_prefix="web-query")
        self._scene: dict[str, Any] | None = None
        self._scene_at = 0.0
        self.app = web.Application(middlewares=[_errors])
        self.app.add_routes(
            [
                web.get("/", self.index),
                web.get("/api/scene", self.scene),
                web.get("/api/now", self.now),
                web.get("/api/span", self.span),
                web.get("/api/at", self.at),
                web.get("/api/trajectory", self.trajectory),
                web.get("/api/replay", self.replay),
                web.get("/ws", self.stream),
                web.get("/favicon.ico", self.favicon),
                web.static("/static", STATIC, append_version=False),
            ]
        )

    # ---------------------------------------------------------------- serving

    async def serve(self, sock: socket.socket, stop: threading.Event) -> None:
        loop = asyncio.get_running_loop()
        self.agent.hub.bind(loop)
        runner = web.AppRunner(self.app, access_log=None, handle_signals=False, shutdown_timeout=1.0)
        await runner.setup()
        await web.SockSite(runner, sock).start()
        status = asyncio.ensure_future(self._status_loop())
        try:
            while not stop.is_set():
                await asyncio.sleep(0.1)
        finally:
            status.cancel()
            self.agent.hub.broadcast({"type": "bye", "reason": "the web agent is stopping"})
            for client in list(self.agent.hub.clients):
                self.agent.hub.remove(client)
                with contextlib.suppress(Exception):
                    await client.ws.close(message=b"the web agent is stopping")
            await runner.cleanup()
            self.executor.shutdown(wait=False, cancel_futures=True)

    async def _status_loop(self) -> None:
        while True:
            await asyncio.sleep(STATUS_EVERY_S)
            if self.agent.hub.clients:
                self.agent.hub.broadcast(self.status())

    def status(self) -> dict[str, Any]:
        return {
            "type": "status",
            "time": time.time(),
            "router": self.agent.router_connected(),
            "agents": self.agent.live_agents(),
            "last_sample": self.agent.hub.last_sample or None,
        }

    async def _blocking(self, function: Callable[..., Any], *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self.executor, function, *args)

    # ---------------------------------------------------------------- the page

    async def index(self, _request: web.Request) -> web.StreamResponse:
        return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    async def favicon(self, _request: web.Request) -> web.Response:
        return web.Response(status=204)

    async def scene(self, _request: web.Request) -> web.Response:
        if self._scene is None or time.monotonic() - self._scene_at > SCENE_FRESH_S:
            self._scene = await self._blocking(self._make_scene)
            self._scene_at = time.monotonic()
        return _json(self._scene)

    def _make_scene(self) -> dict[str, Any]:
        building = self.agent.building
        found = scene(building, single=self.agent.single)
        for room in found["rooms"]:
            view = building.room(room["id"])
            settings = view.context
            room["context"] = {
                "proximity_cm": settings.proximity_cm,
                "facing_deg": settings.facing_deg,
                "facing_range_cm": settings.facing_range_cm,
                "zone_sigma_k": settings.zone_sigma_k,
            }
            for floor_scene, floor in zip(room["floors"], view.floors, strict=True):
                floor_scene["students"] = students(view, floor)
        found["web"] = {"agent": self.agent.agent_id, "token": self.agent.token_key}
        return found

    async def now(self, _request: web.Request) -> web.Response:
        prefixes = [self.agent.prefix(room) for room in self.agent.rooms]
        objects = await self._blocking(queries.context_objects, self.agent.session, prefixes)
        return _json(
            {
                "time": time.time(),
                "rooms": {room: objects[prefix] for room, prefix in zip(self.agent.rooms, prefixes, strict=True)},
                "status": self.status(),
            }
        )

    async def span(self, _request: web.Request) -> web.Response:
        prefixes = sorted(set(self.agent.history_prefixes.values()))
        found = await self._blocking(queries.history_span, self.agent.session, prefixes)
        found["now"] = time.time()
        return _json(found)

    def _things(self) -> list[tuple[str, str]]:
        """Every object and terminal of every room, with the prefix its history is asked under."""
        history = self.agent.history_prefixes
        found: list[tuple[str, str]] = []
        for room in self.agent.building.rooms:
            found += [(history[room.id], obj.id) for obj in room.objects]
            found += [(history[room.id], terminal.id) for terminal in room.terminals]
        return found

    def _players(self) -> list[tuple[str, str, str]]:
        """``(history prefix, room, player)`` of every floor's students."""
        history = self.agent.history_prefixes
        assert self._scene is not None
        return [
            (history[room["id"]], room["id"], player)
            for room in self._scene["rooms"]
            for floor in room["floors"]
            for player in floor["students"]
        ]

    async def at(self, request: web.Request) -> web.Response:
        t = _number(request, "t")
        if self._scene is None:
            self._scene = await self._blocking(self._make_scene)
        session = self.agent.session
        things = self._things()
        poses = self._blocking(queries.where_at, session, things, t)
        players = sorted({(prefix, player) for prefix, _room, player in self._players()})
        steps = self._blocking(queries.floor_events, session, players, t - FLOOR_LOOKBACK_S, t)
        said = self._blocking(queries.events, session, things, t - FEED_LOOKBACK_S, t, "context")
        objects, floor_events, context_events = await asyncio.gather(poses, steps, said)
        return _json(
            {"t": t, "objects": objects, "tiles": tiles_at(floor_events), "events": context_events[-FEED_EVENTS:]}
        )

    async def trajectory(self, request: web.Request) -> web.Response:
        object_id = request.query.get("object", "")
        seconds = _number(request, "seconds", 300.0)
        end = request.query.get("to")
        things = dict((obj, prefix) for prefix, obj in self._things())
        if object_id not in things:
            known = ", ".join(sorted(things)) or "none"
            raise BadRequest(f"object={object_id!r} is no object of the deployment (known: {known})")
        until = _number(request, "to") if end else None
        start = (until if until is not None else time.time()) - seconds
        found = await self._blocking(queries.trajectory, self.agent.session, things[object_id], object_id, start, until)
        return _json(found)

    async def replay(self, request: web.Request) -> web.Response:
        start, end = _number(request, "from"), _number(request, "to")
        if end <= start:
            raise BadRequest(f"to={end} is not after from={start}")
        if end - start > MAX_REPLAY_S:
            raise BadRequest(f"the interval is {end - start:.0f} s; replay at most {MAX_REPLAY_S:.0f} s at a time")
        if self._scene is None:
            self._scene = await self._blocking(self._make_scene)
        session = self.agent.session
        things = self._things()
        paths = self._blocking(queries.trajectories, session, things, start, end)
        players = sorted({(prefix, player) for prefix, _room, player in self._players()})
        steps = self._blocking(queries.floor_events, session, players, start, end)
        said = self._blocking(queries.events, session, things, start, end, "context")
        objects, floor_events, context_events = await asyncio.gather(paths, steps, said)
        return _json(
            {
                "from": start,
                "to": end,
                "objects": objects,
                "floor_events": floor_events,
                "context_events": context_events,
            }
        )

    # ---------------------------------------------------------------- the stream

    async def stream(self, request: web.Request) -> web.StreamResponse:
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=1 << 16)
        await ws.prepare(request)
        client = Client(ws)
        hub = self.agent.hub
        await ws.send_str(_encoder.encode({**self.status(), "type": "hello"}).decode())
        hub.add(client)
        pump = asyncio.ensure_future(client.pump())
        try:
            async for message in ws:  # the page says nothing that matters; reading keeps the socket served
                if message.type == WSMsgType.ERROR:
                    break
        finally:
            hub.remove(client)
            pump.cancel()
        return ws


def tiles_at(events: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Who stood on which tile after ``events`` (floor events in time order): ``{floor: [{tile, player}]}``."""
    standing: dict[tuple[str, str], int] = {}
    for event in events:
        key = (str(event.get("floor", "")), str(event.get("object", "")))
        if event.get("type") == "player-entered":
            standing[key] = int(event.get("tile", 0))
        elif event.get("type") == "player-left" and standing.get(key) == event.get("tile"):
            del standing[key]
    found: dict[str, list[dict[str, Any]]] = {}
    for (floor, player), tile in sorted(standing.items()):
        found.setdefault(floor, []).append({"tile": tile, "player": player})
    return found
