"""A building on this machine, for the tests: its deployment text, objects that walk, and sessions on its routers.

Every router listens on a loopback address of its own (127.0.1.1 the building, 127.0.2.1 and 127.0.3.1
the rooms), standing in for three hosts. The room ``attic`` has a router in the deployment that nobody
starts: an empty room the building still lists.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from roomsense.agents.building.agent import BuildingContextAgent
from roomsense.agents.object.agent import ObjectAgent
from roomsense.agents.runtime import open_session, put_message, reply_json, stamp
from roomsense.protocol.building import Building
from roomsense.protocol.deployment import ObjectConfig, ReaderConfig
from roomsense.protocol.messages import Pose, Scan, TagRead

from ...support.network import free_port
from ...support.rooms import cart
from ...support.waiting import wait_for

BUILDING_HOST, EAST_HOST, WEST_HOST, ATTIC_HOST = "127.0.1.1", "127.0.2.1", "127.0.3.1", "127.0.4.1"


def building_text(building_port: int, east_port: int, west_port: int, attic_port: int) -> str:
    def objects(*ids: str) -> str:
        return "".join(cart(object_id).replace("[[objects]]", "[[rooms.objects]]") for object_id in ids)

    return f"""
site = "lab"
description = "two rooms and an attic"

[zenoh]
connect = ["tcp/{BUILDING_HOST}:{building_port}"]
router_listen = ["tcp/{BUILDING_HOST}:{building_port}"]

[kqml]
host = "127.0.0.1"
port = {free_port()}

[[rooms]]
id = "east"
router_listen = ["tcp/{EAST_HOST}:{east_port}"]
kqml = {{ enabled = false }}
{objects("stand", "cart")}
[[rooms.zones]]
id = "desk"
polygon = [[0.0, 0.0], [200.0, 0.0], [200.0, 200.0], [0.0, 200.0]]

[[rooms]]
id = "west"
router_listen = ["tcp/{WEST_HOST}:{west_port}"]
kqml = {{ enabled = false }}
{objects("tv")}
[[rooms.zones]]
id = "sofa"
polygon = [[400.0, 0.0], [700.0, 0.0], [700.0, 200.0], [400.0, 200.0]]

[[rooms]]
id = "attic"
router_listen = ["tcp/{ATTIC_HOST}:{attic_port}"]
kqml = {{ enabled = false }}
"""


@dataclass
class Carrier:
    """An object's agent as its wire shows it, on a real session: a token per room, poses, a state queryable.

    It holds one session (to the router of the room it started in) for its whole walk, so one source
    speaks for it in every room, and one sequence counter runs on across rooms.
    """

    session: zenoh.Session
    site: str
    object_id: str
    seq: int = 0
    room: str = ""
    latest: Pose | None = None
    tokens: dict[str, Any] = field(default_factory=dict)
    queryable: Any = None

    def __post_init__(self) -> None:
        now, _, _ = stamp(self.session)
        self.seq = int(now * 1000)
        self.queryable = self.session.declare_queryable(
            f"{self.site}/*/objects/{self.object_id}/state", self._state, complete=False
        )

    def _state(self, query: zenoh.Query) -> None:
        room = self.room or next(iter(self.tokens), "")
        if room:
            body = {"object": self.object_id, "pose": self.latest, "seq": self.seq, "messages": []}
            reply_json(query, f"{self.site}/{room}/objects/{self.object_id}/state", body)
        query.drop()

    def enter(self, room: str) -> None:
        """Declare the object's token under ``room`` (an agent handing over declares the new one first)."""
        self.tokens[room] = self.session.liveliness().declare_token(
            f"{self.site}/{room}/agents/object/{self.object_id}"
        )

    def leave(self, room: str) -> None:
        self.tokens.pop(room).undeclare()

    def pose(self, room: str, x: float, y: float, heading: float | None = 0.0, *, seq: int | None = None) -> Pose:
        """Publish a pose under ``room`` with the next seq (or ``seq``, for a late one); returns it."""
        if seq is None:
            self.seq += 1
            seq = self.seq
        now, hlc, timestamp = stamp(self.session)
        pose = Pose(
            object=self.object_id,
            seq=seq,
            time=now,
            x=x,
            y=y,
            heading=heading,
            sigma_xy=2.0,
            sigma_heading=None if heading is None else 1.0,
            readers=("R1", "R2", "R3", "R4"),
            estimator="rigid",
            hlc=hlc,
            room=room,
        )
        put_message(self.session, f"{self.site}/{room}/objects/{self.object_id}/pose", pose, timestamp=timestamp)
        if self.latest is None or seq > self.latest.seq:
            self.latest = pose
            self.room = room
        return pose

    def close(self) -> None:
        for token in self.tokens.values():
            token.undeclare()
        self.tokens.clear()
        self.queryable.undeclare()


class Walker:
    """A real object agent whose estimator returns the pose the test sets, in the room the test names.

    A pose in another room than the agent's hands the object over, as a pose on another room's carpet does.
    """

    def __init__(self, session: zenoh.Session, building: Building, object_id: str) -> None:
        self.session = session
        self.object_id = object_id
        self._next: Pose | None = None
        obj = ObjectConfig(id=object_id, a=40.0, b=40.0, readers=(ReaderConfig(id="R1", offset=(0.0, 0.0)),))
        room = building.room(building.room_of_object(object_id))
        self.agent = ObjectAgent(room, obj, self._estimate, keepalive_s=3600.0).start(session)

    def _estimate(self, _scan: Scan) -> Pose | None:
        return self._next

    def place(self, room: str, x: float, y: float, heading: float | None = 0.0) -> None:
        self._next = Pose(
            object=self.object_id,
            seq=0,
            time=0.0,
            x=x,
            y=y,
            heading=heading,
            sigma_xy=2.0,
            sigma_heading=None if heading is None else 1.0,
            readers=("R1",),
            estimator="scripted",
            room=room,
        )
        now, _, timestamp = stamp(self.session)
        scan = Scan(object=self.object_id, seq=self.agent.next_scan_seq(), time=now, reads=(TagRead("R1", now),))
        self.agent.process(scan, timestamp)

    def close(self) -> None:
        self.agent.close()


@dataclass
class House:
    folder: Path
    building: Building
    opened: list[zenoh.Session] = field(default_factory=list)
    carriers: list[Carrier] = field(default_factory=list)
    walkers: list[Walker] = field(default_factory=list)
    agents: list[BuildingContextAgent] = field(default_factory=list)

    def session(self, room: str | None = None) -> zenoh.Session:
        """A client session on ``room``'s router (``None``: the building router)."""
        view = self.building.site_view() if room is None else self.building.room(room)
        session = open_session(view, wait_s=10.0)
        self.opened.append(session)
        return session

    def carrier(self, object_id: str, room: str) -> Carrier:
        """An object that starts in ``room``: its token there, on a session to that room's router."""
        carrier = Carrier(self.session(room), self.building.site, object_id)
        carrier.enter(room)
        self.carriers.append(carrier)
        for agent in self.agents:
            self.reaches(carrier.session, agent)
        return carrier

    def walker(self, object_id: str) -> Walker:
        """A real object agent for ``object_id``, on a session to the router of the room it is listed in."""
        room = self.building.room_of_object(object_id)
        walker = Walker(self.session(room), self.building, object_id)
        self.walkers.append(walker)
        for agent in self.agents:
            self.reaches(walker.session, agent)
        return walker

    def reaches(self, session: zenoh.Session, agent: BuildingContextAgent) -> None:
        """Wait until ``session`` gets an answer from ``agent``'s queryable: the routers have linked and have the
        agent's declarations (its subscribers are declared before its queryable)."""

        def answered() -> bool:
            return any(reply.ok is not None for reply in session.get(agent.keys.prefix + "/context/stats", timeout=1.0))

        wait_for(answered, 20.0, f"an answer of {agent.token_key}")

    def agent(self, **options: Any) -> BuildingContextAgent:
        """The building context agent, started on its own session to the building router (not run: no rebuild)."""
        agent = BuildingContextAgent(self.building, **options).start(self.session())
        self.agents.append(agent)
        return agent

    def sees(self, session: zenoh.Session, token_key: str) -> None:
        """Wait until ``session`` sees a liveliness token (the routers have linked and routed it)."""
        wait_for(lambda: list(session.liveliness().get(token_key, timeout=1.0)), 20.0, f"{token_key} seen")
