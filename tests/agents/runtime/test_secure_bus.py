"""The secure profile on real routers: a building router and a room router on their own loopback addresses,
TLS only, one identity per agent, Zenoh's access control; every refusal proved with a real client."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from roomsense.agents.context.agent import ContextAgent
from roomsense.agents.runtime import SessionError, open_router, open_session, put_message, stamp
from roomsense.agents.runtime.credentials import SecureSetup, secure_building
from roomsense.agents.runtime.identity import IDENTITY_ENVIRONMENT
from roomsense.agents.runtime.kqml import kqml_client_options
from roomsense.kqml.client import KqmlClient
from roomsense.kqml.errors import AuthenticationFailed, KqmlError, TransportError
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import Pose

from ...support.network import free_port
from ...support.processes import roomsense_command
from ...support.replies import get_json
from ...support.scripted import ScriptedObject
from ...support.waiting import wait_for

CART_READERS = """readers = [
  { id = "R1", offset = [20.5, -23.5] }, { id = "R2", offset = [-20.5, -23.5] },
  { id = "R3", offset = [-20.5, 23.5] }, { id = "R4", offset = [20.5, 23.5] },
]
"""


def building_toml(building: int, hall: int, annex: int, kqml: int) -> str:
    """Two rooms and the building router, each router on a loopback address of its own (three 'hosts')."""
    room = """
[[rooms.carpets]]
id = "{carpet}"
pad_width = 60.0
pad_height = 60.0
tag_width = 8.5
tag_height = 5.5
pads_m = 5
pads_n = 3
columns = 7
rows = 11
origin = [{x}, 0.0]
"""
    return f"""
site = "lab"
[zenoh]
connect = ["tls/127.0.1.1:{building}"]
router_listen = ["tls/127.0.1.1:{building}"]
[kqml]
enabled = false

[[rooms]]
id = "hall"
router_listen = ["tls/127.0.2.1:{hall}"]
[rooms.kqml]
host = "127.0.2.1"
port = {kqml}
{room.format(carpet="hall-carpet", x=0.0)}
[[rooms.objects]]
id = "stand"
a = 49.0
b = 55.0
{CART_READERS}
[[rooms.objects]]
id = "tv"
a = 49.0
b = 55.0
{CART_READERS}
[[rooms.zones]]
id = "stage"
polygon = [[0.0, 0.0], [200.0, 0.0], [200.0, 180.0], [0.0, 180.0]]

[[rooms]]
id = "annex"
router_listen = ["tls/127.0.3.1:{annex}"]
[rooms.kqml]
enabled = false
{room.format(carpet="annex-carpet", x=1000.0)}
"""


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> SecureSetup:
    folder = tmp_path_factory.mktemp("secure-building")
    text = building_toml(free_port(), free_port(), free_port(), free_port())
    return secure_building(folder, text, security_toml='profile = "secure"\napps = ["operator", "wall"]\n')


@pytest.fixture(scope="module")
def routers(setup: SecureSetup) -> Iterator[dict[str, zenoh.Session]]:
    """The building router, and the rooms' routers linked to it."""
    with (
        open_router(setup.deployment("building")) as building,
        open_router(setup.deployment("hall")) as hall,
        open_router(setup.deployment("annex")) as annex,
    ):
        yield {"building": building, "hall": hall, "annex": annex}


@pytest.fixture
def sessions(routers: dict[str, zenoh.Session]) -> Iterator[Callable[..., zenoh.Session]]:
    """``open(deployment, kind, id)`` opens a session as that agent's identity (no kind: the app's)."""
    opened: list[zenoh.Session] = []

    def open_one(deployment: Deployment, kind: str | None = None, agent_id: str = "main") -> zenoh.Session:
        session = open_session(deployment, wait_s=10.0, as_agent=None if kind is None else (kind, agent_id))
        opened.append(session)
        return session

    yield open_one
    for session in reversed(opened):
        session.close()


def plain_client(endpoint: str, **settings: Any) -> zenoh.Config:
    """A client config of no roomsense code: what any Zenoh program would open."""
    conf = zenoh.Config()
    for path, value in {
        "mode": "client",
        "connect/endpoints": [endpoint],
        "scouting/multicast/enabled": False,
        **settings,
    }.items():
        conf.insert_json5(path, json.dumps(value))
    return conf


def pose(object_id: str, x: float, y: float, seq: int, time: float) -> Pose:
    return Pose(
        object=object_id, seq=seq, time=time, x=x, y=y, heading=0.0, sigma_xy=2.0, sigma_heading=1.0,
        readers=("R1",), estimator="forged",
    )  # fmt: skip


class Collector:
    """A subscriber on ``key`` that keeps every sample's key and payload, and a queryable that marks
    when a probe query arrived: a sample put before the probe, on the same session, arrives before it."""

    def __init__(self, session: zenoh.Session, key: str, probe: str) -> None:
        self.samples: list[tuple[str, bytes]] = []
        self.probed = threading.Event()
        self._subscriber = session.declare_subscriber(key, self._on_sample)
        self._queryable = session.declare_queryable(probe, self._on_query)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self.samples.append((str(sample.key_expr), sample.payload.to_bytes()))

    def _on_query(self, query: zenoh.Query) -> None:
        self.probed.set()
        query.reply(str(query.key_expr), b"probed")

    def keys_seen(self) -> list[str]:
        return [key for key, _ in self.samples]


def probe_until_seen(asker: zenoh.Session, collector: Collector, probe: str) -> None:
    """Ask ``probe`` until the collector's queryable has it (its route takes a moment to be known)."""

    def asked() -> bool:
        list(asker.get(probe, timeout=1.0))
        return collector.probed.is_set()

    wait_for(asked, timeout=15.0, what=f"the probe {probe}")


# ---------------------------------------------------------------- sessions: TLS and passwords


def test_a_client_without_tls_gets_no_session(setup: SecureSetup, routers: dict[str, zenoh.Session]) -> None:
    hall = setup.deployment("hall")
    endpoint = hall.zenoh.connect[0]
    plain_tcp = "tcp/" + endpoint.removeprefix("tls/")
    password = (setup.folder / "var/credentials/identities/app.operator.password").read_text().strip()
    user = {"transport/auth/usrpwd/user": "app.operator", "transport/auth/usrpwd/password": password}
    with pytest.raises(zenoh.ZError):
        zenoh.open(plain_client(plain_tcp, **user))  # the router listens with TLS only: nothing answers on TCP
    with pytest.raises(zenoh.ZError):
        zenoh.open(plain_client(endpoint, **user))  # TLS without the deployment's CA: the router is not trusted
    with pytest.raises(SessionError, match=r"tcp/127\.0\.2\.1:\d+ is not TLS.*secure profile"):
        open_session(hall, connect=[plain_tcp], wait_s=0)
    ca = str(setup.folder / "var/credentials/ca.pem")
    with zenoh.open(plain_client(endpoint, **user, **{"transport/link/tls/root_ca_certificate": ca})) as app:
        assert list(app.info.routers_zid()) == [routers["hall"].zid()]


def test_a_wrong_password_gets_no_session(
    setup: SecureSetup, routers: dict[str, zenoh.Session], monkeypatch: pytest.MonkeyPatch
) -> None:
    hall = setup.deployment("hall")
    ca = str(setup.folder / "var/credentials/ca.pem")
    tls = {"transport/link/tls/root_ca_certificate": ca}
    for user, password in (("object.tv", "not-its-password"), ("nobody", "x"), ("", "")):
        auth = {"transport/auth/usrpwd/user": user, "transport/auth/usrpwd/password": password} if user else {}
        with pytest.raises(zenoh.ZError):
            zenoh.open(plain_client(hall.zenoh.connect[0], **tls, **auth))
    # the runtime's own sessions say which identity was refused
    tv = setup.folder / "var/credentials/identities/object.tv.password"
    kept = tv.read_text()
    try:
        tv.write_text("a-guess\n")
        with pytest.raises(SessionError, match=r"as identity object\.tv"):
            open_session(hall, as_agent=("object", "tv"), wait_s=0)
    finally:
        tv.write_text(kept)
    monkeypatch.setenv(IDENTITY_ENVIRONMENT, "object.nobody")
    with pytest.raises(Exception, match=r"no identity 'object\.nobody'"):
        open_session(hall, wait_s=0)
    monkeypatch.delenv(IDENTITY_ENVIRONMENT)
    with open_session(hall, as_agent=("object", "tv"), wait_s=10.0) as session:
        assert list(session.info.routers_zid()) == [routers["hall"].zid()]


# ---------------------------------------------------------------- access control


def test_nobody_but_stand_puts_a_pose_for_stand_and_the_context_is_unchanged(
    setup: SecureSetup, sessions: Callable[..., zenoh.Session]
) -> None:
    hall = setup.deployment("hall")
    building = setup.deployment("building")
    witness = sessions(building, "history")  # the building store's identity: it may serve history/**, as the probe
    collector = Collector(witness, "lab/**", "lab/hall/history/probe")
    app = sessions(building)  # app.operator, on the building router: two router hops from the witness
    tv = sessions(hall, "object", "tv")
    with ContextAgent(hall).start(sessions(hall, "context")) as _context:
        stand = ScriptedObject(sessions(hall, "object", "stand"), hall, "stand")
        try:
            stand.place(100.0, 100.0)
            wait_for(lambda: "lab/hall/objects/stand/pose" in collector.keys_seen(), what="stand's own pose")
            wait_for(
                lambda: get_json(app, "lab/hall/context/objects/stand").get("pose", {}).get("x") == 100.0,
                what="the context showing stand's own pose",
            )
            before = len(collector.samples)
            tokens: list[zenoh.LivelinessToken] = []
            now, _, _ = stamp(app)
            for n, forger in enumerate((app, tv)):
                forged = pose("stand", 400.0 + n, 50.0, 10**12 + n, now)
                for _ in range(5):
                    put_message(forger, "lab/hall/objects/stand/pose", forged)
                    put_message(forger, "lab/annex/objects/stand/pose", forged)
                tokens.append(forger.liveliness().declare_token("lab/hall/agents/object/stand"))
                collector.probed.clear()
                probe_until_seen(forger, collector, "lab/hall/history/probe")
            assert all(b"forged" not in payload for _, payload in collector.samples[before:])
            holders = [str(r.ok.key_expr) for r in witness.liveliness().get("lab/**", timeout=2.0) if r.ok]
            assert holders.count("lab/hall/agents/object/stand") == 1
            shown = get_json(app, "lab/hall/context/objects/stand")
            assert shown["pose"]["x"] == 100.0 and shown["pose"]["estimator"] == "scripted"
            assert get_json(app, "lab/hall/context/zones/stage")["objects"] == ["stand"]
        finally:
            stand.close()


def test_an_object_publishes_only_its_own_keys_in_every_room(
    setup: SecureSetup, sessions: Callable[..., zenoh.Session]
) -> None:
    hall = setup.deployment("hall")
    witness = sessions(setup.deployment("building"), "history")
    collector = Collector(witness, "lab/**", "lab/annex/history/probe")
    tv = sessions(hall, "object", "tv")
    for key in (
        "lab/hall/objects/tv/pose",  # its own, in its room
        "lab/annex/objects/tv/pose",  # its own, in the room it moves to
        "lab/hall/objects/stand/pose",
        "lab/hall/context/events",
        "lab/hall/history/probe",
        "lab/hall/agents/object/stand",
    ):
        tv.put(key, b"tv says")
    probe_until_seen(tv, collector, "lab/annex/history/probe")
    assert sorted(collector.keys_seen()) == ["lab/annex/objects/tv/pose", "lab/hall/objects/tv/pose"]
    token = tv.liveliness().declare_token("lab/hall/agents/object/tv")
    wait_for(
        lambda: (
            [str(r.ok.key_expr) for r in witness.liveliness().get("lab/*/agents/**", timeout=2.0) if r.ok]
            == ["lab/hall/agents/object/tv"]
        ),
        what="tv's own token, seen across the routers",
    )
    token.undeclare()


def test_the_context_publishes_its_events_and_an_app_subscribes_and_queries_but_publishes_nothing(
    setup: SecureSetup, sessions: Callable[..., zenoh.Session]
) -> None:
    hall = setup.deployment("hall")
    building = setup.deployment("building")
    app = sessions(building)
    events: list[dict[str, Any]] = []
    app.declare_subscriber("lab/*/context/events", lambda s: events.append(json.loads(s.payload.to_bytes())))
    with ContextAgent(hall).start(sessions(hall, "context")):
        tv = ScriptedObject(sessions(hall, "object", "tv"), hall, "tv")
        try:
            wait_for(lambda: get_json(app, "lab/hall/context/objects/tv").get("alive"), what="tv alive")
            tv.place(50.0, 50.0)
            wait_for(
                lambda: any(e.get("zone") == "stage" and e.get("object") == "tv" for e in events),
                what="the context's zone event for tv, at an app two hops away",
            )
            assert get_json(app, "lab/hall/context/zones/stage")["objects"] == ["tv"]
        finally:
            tv.close()
    witness = sessions(building, "history")
    collector = Collector(witness, "lab/**", "lab/hall/history/probe")
    for key in ("lab/hall/context/events", "lab/hall/objects/tv/pose", "lab/building/context/rooms"):
        app.put(key, b"app says")
    app.declare_queryable("lab/hall/context/objects", lambda q: q.reply(str(q.key_expr), b"app answers"))
    probe_until_seen(app, collector, "lab/hall/history/probe")
    assert collector.samples == []
    other = sessions(hall, "object", "stand")
    answers = [r.ok.payload.to_bytes() for r in other.get("lab/hall/context/objects", timeout=2.0) if r.ok]
    assert b"app answers" not in answers


def test_the_router_knows_every_identity_and_denies_by_default(setup: SecureSetup) -> None:
    acl = json.loads(setup.router_config("hall").get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    subjects = {s["id"] for s in acl["subjects"]}
    assert {"object.stand", "object.tv", "context.hall", "context.annex", "app.operator", "app.wall"} <= subjects
    tls = json.loads(setup.router_config("hall").get_json("transport/link/tls"))
    assert tls["listen_certificate"].endswith("servers/router.hall.pem")
    credentials = setup.folder / "var/credentials"
    assert all(os.stat(path).st_mode & 0o777 == (0o700 if path.is_dir() else 0o600) for path in credentials.rglob("*"))
    assert isinstance(credentials, Path)


# ---------------------------------------------------------------- the room's KQML facilitator


def test_the_facilitator_speaks_tls_and_takes_each_agents_own_credentials(
    setup: SecureSetup, sessions: Callable[..., zenoh.Session]
) -> None:
    hall = setup.deployment("hall")
    with ContextAgent(hall).start(sessions(hall, "context")) as context:
        stand = ScriptedObject(sessions(hall, "object", "stand"), hall, "stand")
        try:
            stand.place(120.0, 60.0)
            server = context.serve_kqml()
            assert server.server.config.ssl is not None and server.server.config.secret is None
            options = kqml_client_options(hall)  # the app's: app.operator, its password, TLS to the CA
            assert options["user"] == "app.operator"

            async def ask(**given: Any) -> Any:
                name = given.get("user", "intruder")
                async with KqmlClient(hall.kqml.host, server.port, name=name, timeout=3.0, **given) as c:
                    return await c.ask_one("(pose stand ?x ?y ?h)")

            def answered() -> Any:
                return asyncio.run(ask(**options))

            assert wait_for(answered, what="stand's pose over KQML")[2] == 120.0  # type: ignore[index]
            with pytest.raises(AuthenticationFailed, match="asks for credentials"):
                asyncio.run(ask(ssl=options["ssl"]))
            with pytest.raises(KqmlError, match=r"authentication failed for app\.operator"):
                asyncio.run(ask(ssl=options["ssl"], user="app.operator", secret="a guess"))
            with pytest.raises(TransportError):
                asyncio.run(ask(user="app.operator", secret=options["secret"]))  # no TLS
        finally:
            stand.close()


# ---------------------------------------------------------------- commands as real processes


@pytest.mark.slow
def test_roomsense_commands_find_their_own_identity(setup: SecureSetup, sessions: Callable[..., zenoh.Session]) -> None:
    hall = setup.deployment("hall")
    folder = str(setup.folder)
    with ContextAgent(hall).start(sessions(hall, "context")):
        stand = ScriptedObject(sessions(hall, "object", "stand"), hall, "stand")
        try:
            stand.place(80.0, 40.0)
            query = ("query", "-d", folder, "--room", "hall", "context", "objects/stand", "--wait", "10")

            def answered() -> Any:
                done = subprocess.run(roomsense_command(*query), capture_output=True, text=True, timeout=60)
                return done if done.returncode == 0 and '"x": 80.0' in done.stdout else None

            wait_for(answered, timeout=30.0, what="roomsense query answered as app.operator")
            refused = subprocess.run(
                roomsense_command(*query[:-2], "--wait", "0"),
                capture_output=True,
                text=True,
                timeout=60,
                env={**os.environ, IDENTITY_ENVIRONMENT: "app.nobody"},
            )
            assert refused.returncode == 2 and "no identity 'app.nobody'" in refused.stderr
        finally:
            stand.close()
