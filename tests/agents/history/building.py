"""A building for the history store's tests: its routers on loopback addresses of their own, and walking objects.

The building router listens on 127.0.1.1, the rooms' routers on 127.0.2.1, 127.0.3.1 and 127.0.4.1 (three
hosts stood in for), each room's linked to the building's. A :class:`Walker` is an object's agent as the
wire shows it across a handover: one session (one source) for its whole walk, one sequence counter, a
token under the room it is in, ``object-leaving`` / ``object-entering`` at a handover, and a real
:class:`~roomsense.agents.object.ring.StateRing` behind its state queryable, so a store backfills from
it wherever it is.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends import HistoryBackend
from roomsense.agents.history.scope import HistoryScope
from roomsense.agents.object.ring import StateRing
from roomsense.agents.runtime import open_router, open_session, put_message, query_params, reply_json, stamp
from roomsense.agents.runtime.deployment import load_building
from roomsense.protocol.building import Building
from roomsense.protocol.messages import ObjectEntering, ObjectLeaving, Pose

from ...support.network import free_port
from ...support.rooms import cart, write_deployment
from ...support.waiting import wait_for

HOSTS = {"building": "127.0.1.1", "east": "127.0.2.1", "west": "127.0.3.1", "hall": "127.0.4.1"}
ROOMS = ("east", "west", "hall")

_STAGE = """
[[rooms.zones]]
id = "stage"
polygon = [[0.0, 0.0], [200.0, 0.0], [200.0, 200.0], [0.0, 200.0]]
"""


def building_text(db: str, *, own: dict[str, str] | None = None) -> str:
    """Site ``lab``: rooms east (objects cart and stand), west and hall, each with a zone ``stage``; the building's
    history in ``db``, and a ``[rooms.history]`` of their own for the rooms of ``own`` (room → its db)."""
    own = own or {}
    objects = {"east": ("cart", "stand"), "west": (), "hall": ()}
    rooms = []
    for room in ROOMS:
        history = f'history = {{ db = "{own[room]}", batch_ms = 20.0 }}\n' if room in own else ""
        listed = "".join(cart(object_id).replace("[[objects]]", "[[rooms.objects]]") for object_id in objects[room])
        rooms.append(
            f'\n[[rooms]]\nid = "{room}"\nrouter_listen = ["tcp/{HOSTS[room]}:{free_port()}"]\n'
            f"kqml = {{ enabled = false }}\n{history}{_STAGE}{listed}"
        )
    router = f"tcp/{HOSTS['building']}:{free_port()}"
    return f"""
site = "lab"
description = "three rooms"

[zenoh]
router_listen = ["{router}"]
connect = ["{router}"]

[kqml]
enabled = false

[history]
db = "{db}"
batch_ms = 20.0

[validation]
ad_hoc_objects = true
{"".join(rooms)}"""


@dataclass
class Walker:
    """An object's agent as the wire shows it, walking from room to room on one session."""

    session: zenoh.Session
    site: str
    object_id: str
    room: str
    ring: StateRing = field(default_factory=lambda: StateRing(4096))
    seq: int = 0
    token: Any = None
    queryable: Any = None

    def __post_init__(self) -> None:
        now, _, _ = stamp(self.session)
        self.seq = int(now * 1000)
        self._declare()

    def _declare(self) -> None:
        prefix = f"{self.site}/{self.room}"
        self.token = self.session.liveliness().declare_token(f"{prefix}/agents/object/{self.object_id}")
        self.queryable = self.session.declare_queryable(f"{prefix}/objects/{self.object_id}/state", self._state)

    def _state(self, query: zenoh.Query) -> None:
        params = query_params(query)
        since = int(params["since"]) if "since" in params else None
        body = {"object": self.object_id, **self.ring.snapshot(since), "seq_base": self.seq_base}
        reply_json(query, f"{self.site}/{self.room}/objects/{self.object_id}/state", body)
        query.drop()

    @property
    def seq_base(self) -> int:
        first = self.ring.first_seq
        return self.seq if first is None else first - 1

    def _next(self) -> int:
        self.seq += 1
        return self.seq

    def pose(self, x: float, y: float, *, publish: bool = True) -> Pose:
        """The next pose in the room it is in, published (or only kept in its ring: a sample the store missed)."""
        now, hlc, timestamp = stamp(self.session)
        pose = Pose(
            object=self.object_id,
            seq=self._next(),
            time=now,
            x=x,
            y=y,
            heading=0.0,
            sigma_xy=2.0,
            sigma_heading=1.0,
            readers=("R1", "R2", "R3", "R4"),
            estimator="rigid",
            hlc=hlc,
            room=self.room,
        )
        self.ring.append(pose)
        if publish:
            put_message(
                self.session, f"{self.site}/{self.room}/objects/{self.object_id}/pose", pose, timestamp=timestamp
            )
        return pose

    def _event(self, cls: type, **fields: Any) -> None:
        now, hlc, timestamp = stamp(self.session)
        event = cls(object=self.object_id, seq=self._next(), time=now, hlc=hlc, **fields)
        self.ring.append(event)
        put_message(
            self.session, f"{self.site}/{self.room}/objects/{self.object_id}/events", event, timestamp=timestamp
        )

    def hand_over(self, to_room: str) -> None:
        """``object-leaving`` in the old room, its token and queryable go, the new room's come, ``object-entering``."""
        self._event(ObjectLeaving, to_room=to_room)
        self.token.undeclare()
        self.queryable.undeclare()
        from_room, self.room = self.room, to_room
        self._declare()
        self._event(ObjectEntering, from_room=from_room)

    def close(self) -> None:
        """Its token and queryable go (the agent stops); a second close does nothing."""
        token, queryable, self.token, self.queryable = self.token, self.queryable, None, None
        if token is not None:
            token.undeclare()
            queryable.undeclare()


@dataclass
class House:
    """A building's routers, running, and sessions on them (closed at the end)."""

    folder: Path
    building: Building
    opened: list[zenoh.Session] = field(default_factory=list)
    walkers: list[Walker] = field(default_factory=list)

    def session(self, room: str | None = None) -> zenoh.Session:
        """A client session on ``room``'s router (``None``: the building router)."""
        view = self.building.site_view() if room is None else self.building.room(room)
        session = open_session(view, wait_s=10.0)
        self.opened.append(session)
        return session

    def walker(self, object_id: str, room: str) -> Walker:
        walker = Walker(self.session(room), self.building.site, object_id, room)
        self.walkers.append(walker)
        return walker

    def close(self) -> None:
        for walker in self.walkers:
            walker.close()
        for session in reversed(self.opened):
            session.close()


def house(tmp_path: Path, text: str) -> Iterator[House]:
    """The building of ``text`` with its building router and every room's router running."""
    folder = write_deployment(tmp_path / "building", text)
    building = load_building(folder)
    with ExitStack() as routers:
        routers.enter_context(open_router(building.site_view()))
        for room in building.rooms:
            routers.enter_context(open_router(building.room(room.id)))
        made = House(folder, building)
        try:
            yield made
        finally:
            made.close()


def start_store(h: House, scope: HistoryScope, backend: HistoryBackend) -> HistoryAgent:
    agent = HistoryAgent(scope.view, backend, scope=scope, backfill_delay_s=0.05)
    return agent.start(h.session())


def stored_seqs(backend: HistoryBackend, object_id: str) -> list[int]:
    return backend.seqs(object_id)


def ask(session: zenoh.Session, selector: str, *, timeout: float = 5.0) -> dict[str, Any]:
    """Every reply to ``selector``: reply key → its decoded JSON (error replies under ``"error"``); two replies on
    one key (two stores answering one query) fail the test."""
    replies: dict[str, Any] = {}
    for reply in session.get(selector, timeout=timeout):
        if reply.ok is not None:
            key = str(reply.ok.key_expr)
            assert key not in replies, f"two replies on {key} to {selector}"
            replies[key] = msgspec.json.decode(reply.ok.payload.to_bytes())
        else:
            replies.setdefault("error", []).append(msgspec.json.decode(reply.err.payload.to_bytes()))
    return replies


def sees(session: zenoh.Session, key: str, timeout: float = 20.0) -> None:
    """Wait until ``session`` sees a liveliness token on ``key`` (the routers linked and routed it)."""
    wait_for(lambda: list(session.liveliness().get(key, timeout=1.0)), timeout, f"{key} seen")
