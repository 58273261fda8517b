"""The web server as an agent of the room: its own Zenoh subscription, the page's questions, one port.

:class:`WebAgent` subscribes to every room it shows (a building's rooms through the building router's
site-wide keys, ``<site>/*/…``), decodes what arrives on its worker and hands it to the :class:`~.hub.Hub`;
its ``run`` is the aiohttp server (:mod:`.app`) on an event loop of its own. The HTTP port is bound in
``declare``, so a port in use fails the start at once, before the agent's token says it serves.
"""

from __future__ import annotations

import asyncio
import errno
import logging
import socket
import threading
import time
from typing import Any

import zenoh

from roomsense.agents.runtime import Agent, Bus, GarbageCounter, Item, UsageError
from roomsense.protocol import codec
from roomsense.protocol.building import BUILDING_ROOM, Building
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import DecodeError
from roomsense.protocol.keys import Keys
from roomsense.protocol.messages import AnyMessage

from .app import WebApp
from .hub import Hub

log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080


def web_address(deployment: Deployment) -> tuple[str, int]:
    """The deployment's ``[web]`` host and port, or the defaults (127.0.0.1:8080) when it has none."""
    web = getattr(deployment, "web", None)
    host = getattr(web, "host", None) or DEFAULT_HOST
    port = getattr(web, "port", None)
    return str(host), DEFAULT_PORT if port is None else int(port)


class WebAgent(Agent):
    """``roomsense web``: a single-page app of the room (or building) on ``http://host:port/``."""

    kind = "web"

    def __init__(
        self,
        deployment: Deployment,
        building: Building,
        *,
        single: bool,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        agent_id: str = "main",
    ) -> None:
        super().__init__(deployment, agent_id)
        self.building = building
        self.single = single
        self.host = host
        self.port = port
        self.watch = deployment.keys if single else Keys.site_wide(building.site)
        """The keys the agent subscribes to: the room's, or every room's of the site."""
        self.hub = Hub()
        self.garbage = GarbageCounter(log, "web agent")
        self.tokens: dict[str, set[str]] = {room.id: set() for room in building.rooms}
        self._tokens_lock = threading.Lock()
        self._socket: socket.socket | None = None
        self.app: WebApp | None = None

    # ---------------------------------------------------------------- hooks

    def declare(self, bus: Bus) -> None:
        self._socket = self._bind()
        self.app = WebApp(self)
        samples = bus.worker(batch_handler=self._forward, name=f"web-{self.agent_id}-samples")
        watch = self.watch
        for key in (
            watch.object_pose(),
            watch.object_events(),
            watch.context_events(),
            watch.floor_events(),
            watch.floor_occupancy(),
            watch.location("*", "estimate"),
        ):
            bus.subscribe(key, samples.on_sample)
        tokens = bus.worker(self._token, name=f"web-{self.agent_id}-tokens")
        bus.watch_tokens(watch.agents_all(), tokens.push, history=True)

    def run(self, stop: threading.Event) -> None:
        assert self.app is not None and self._socket is not None
        asyncio.run(self.app.serve(self._socket, stop))

    def stop(self) -> None:
        if self._socket is not None:
            self._socket.close()
            self._socket = None

    def describe(self) -> str:
        scope = f"{self.watch.prefix}/**"
        views = "map, time travel"
        if any(room.floors for room in self.building.rooms):
            views += ", floor board"
        if any(room.terminals for room in self.building.rooms):
            views += ", terminals"
        return f"web agent {self.agent_id}: {self.url} ({views}), live from {scope}"

    @property
    def url(self) -> str:
        host = self.host if self.host not in ("0.0.0.0", "::", "") else "127.0.0.1"
        return f"http://{host}:{self.bound_port}/"

    @property
    def bound_port(self) -> int:
        return int(self._socket.getsockname()[1]) if self._socket is not None else self.port

    # ---------------------------------------------------------------- the room as seen

    @property
    def rooms(self) -> list[str]:
        return list(self.building.room_ids)

    def prefix(self, room: str) -> str:
        return f"{self.building.site}/{room}"

    @property
    def history_prefixes(self) -> dict[str, str]:
        """Per room, where its history is asked: the room's own store, or the building's one store."""
        found = {}
        for room in self.building.rooms:
            own = self.single or room.history is not None
            found[room.id] = self.prefix(room.id) if own else self.prefix(BUILDING_ROOM)
        return found

    def live_agents(self) -> dict[str, list[str]]:
        with self._tokens_lock:
            return {room: sorted(agents) for room, agents in self.tokens.items()}

    def router_connected(self) -> bool:
        try:
            return any(True for _ in self.session.info.routers_zid())
        except Exception:  # the session is closing
            return False

    # ---------------------------------------------------------------- worker threads

    def _forward(self, items: list[Item]) -> None:
        out: list[dict[str, Any]] = []
        for item in items:
            room = self.watch.room_of(item.key)
            if room is None:
                continue
            try:
                message = codec.decode(item.payload, AnyMessage, codec.format_of(item.encoding))
            except DecodeError as exc:
                self.garbage.count(item.key, "undecodable payload", str(exc))
                continue
            out.append({"room": room, "msg": message, "arrival": item.arrival})
        self.hub.publish(out)

    def _token(self, sample: Any) -> None:
        key = str(sample.key_expr)
        room = self.watch.room_of(key)
        if room is None:
            return
        try:
            kind, agent_id = Keys.of(self.building.site, room).parse_agent_key(key)
        except Exception:
            self.garbage.count(key, "bad token key")
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        name = f"{kind}/{agent_id}"
        with self._tokens_lock:
            agents = self.tokens.setdefault(room, set())
            if alive:
                agents.add(name)
            else:
                agents.discard(name)
        self.hub.publish([{"room": room, "token": name, "alive": alive, "arrival": time.time()}])

    # ---------------------------------------------------------------- the port

    def _bind(self) -> socket.socket:
        try:
            family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
            sock = socket.create_server((self.host, self.port), family=family)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise UsageError(
                    f"web agent: {self.host}:{self.port} is in use (another `roomsense web`?); "
                    "stop that one or give another port with --port (0: any free one)"
                ) from None
            raise UsageError(f"web agent: cannot listen on {self.host}:{self.port}: {exc.strerror}") from None
        sock.setblocking(False)
        return sock
