"""TLS and mTLS from a deployment's ``[zenoh.tls]`` table, end to end over a real in-process router.

A throw-away certificate authority, a router certificate for 127.0.0.1/localhost
and an agent certificate are made with the ``openssl`` command line; the router
and the agents are opened through ``parse_deployment`` → ``open_router`` /
``open_session``, exactly as the CLI does.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import threading
from pathlib import Path

import pytest
import zenoh

from roomsense.agents.runtime import SessionError, open_router, open_session, router_config, zenoh_config
from roomsense.protocol.deployment import Deployment, parse_deployment

from ...support.network import free_port

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="the openssl command line is not installed")

KEY = "lab/r1/tls/probe"

ROUTER_EXTENSIONS = (
    "subjectAltName=IP:127.0.0.1,DNS:localhost\n"
    "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth\n"
)
AGENT_EXTENSIONS = "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=clientAuth\n"


# ---------------------------------------------------------------- a throw-away PKI


def _openssl(*args: str, cwd: Path) -> None:
    result = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True, timeout=30)
    if result.returncode != 0:
        raise RuntimeError(f"openssl {' '.join(args)} failed: {result.stderr.strip()}")


def _make_ca(folder: Path, name: str) -> None:
    _openssl(
        "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
        "-keyout", f"{name}.key", "-out", f"{name}.pem", "-days", "2", "-subj", f"/CN={name}",
        "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign",
        cwd=folder,
    )  # fmt: skip


def _make_leaf(folder: Path, name: str, common_name: str, extensions: str, ca: str) -> None:
    (folder / f"{name}.ext").write_text(extensions)
    _openssl(
        "req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
        "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={common_name}",
        cwd=folder,
    )  # fmt: skip
    _openssl(
        "x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key", "-CAcreateserial",
        "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext",
        cwd=folder,
    )  # fmt: skip


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``ca`` signs ``router`` (SAN 127.0.0.1, localhost) and ``agent``; ``other-ca`` signs ``intruder``."""
    folder = tmp_path_factory.mktemp("pki")
    _make_ca(folder, "ca")
    _make_ca(folder, "other-ca")
    _make_leaf(folder, "router", "localhost", ROUTER_EXTENSIONS, "ca")
    _make_leaf(folder, "agent", "roomsense-agent", AGENT_EXTENSIONS, "ca")
    _make_leaf(folder, "intruder", "intruder", AGENT_EXTENSIONS, "other-ca")
    return folder


# ---------------------------------------------------------------- deployments and traffic


def tls_deployment(folder: Path, endpoint: str, **tls: str | bool) -> Deployment:
    """A room whose agents connect to, and whose router listens on, ``endpoint``, with ``tls`` as ``[zenoh.tls]``.

    File names stay relative: the deployment resolves them against its folder.
    """
    lines = [
        'site = "lab"',
        'room = "r1"',
        "[zenoh]",
        f'connect = ["{endpoint}"]',
        f'router_listen = ["{endpoint}"]',
    ]
    if tls:
        lines.append("[zenoh.tls]")
        lines += [f"{name} = {json.dumps(value)}" for name, value in tls.items()]
    return parse_deployment("\n".join(lines) + "\n", source="deployment.toml", root=str(folder))


def delivers(publisher: zenoh.Session, subscriber: zenoh.Session, payload: bytes, timeout: float = 5.0) -> bool:
    """Whether a put of ``payload`` on one session reaches a subscriber on the other.

    The put is repeated until it arrives, because the subscription needs a
    moment to reach the publisher's side of the router.
    """
    arrived = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        if sample.payload.to_bytes() == payload:
            arrived.set()

    subscription = subscriber.declare_subscriber(KEY, on_sample)
    try:
        rounds = int(timeout / 0.05)
        for _ in range(rounds):
            publisher.put(KEY, payload, timestamp=publisher.new_timestamp())
            if arrived.wait(0.05):
                return True
        return arrived.is_set()
    finally:
        subscription.undeclare()


@pytest.fixture
def tls_endpoint() -> str:
    return f"tls/127.0.0.1:{free_port()}"


# ---------------------------------------------------------------- configuration


def test_tls_table_maps_to_zenoh_link_settings_with_paths_resolved(pki: Path, tls_endpoint: str) -> None:
    deployment = tls_deployment(
        pki,
        tls_endpoint,
        root_ca_certificate="ca.pem",
        listen_certificate="router.pem",
        listen_private_key="router.key",
        connect_certificate="agent.pem",
        connect_private_key="agent.key",
        enable_mtls=True,
    )
    tls = json.loads(zenoh_config(deployment).get_json("transport/link/tls"))
    assert tls["root_ca_certificate"] == str(pki / "ca.pem")
    assert tls["listen_certificate"] == str(pki / "router.pem")
    assert tls["listen_private_key"] == str(pki / "router.key")
    assert tls["connect_certificate"] == str(pki / "agent.pem")
    assert tls["connect_private_key"] == str(pki / "agent.key")
    assert tls["enable_mtls"] is True
    assert json.loads(router_config(deployment).get_json("listen/endpoints")) == [tls_endpoint]

    plain = json.loads(zenoh_config(tls_deployment(pki, tls_endpoint)).get_json("transport/link/tls"))
    assert plain["root_ca_certificate"] is None
    assert plain["enable_mtls"] is None


# ---------------------------------------------------------------- TLS: agents verify the router


def test_tls_put_reaches_a_subscriber_across_the_router(pki: Path, tls_endpoint: str) -> None:
    router_side = tls_deployment(pki, tls_endpoint, listen_certificate="router.pem", listen_private_key="router.key")
    agent_side = tls_deployment(pki, tls_endpoint, root_ca_certificate="ca.pem")
    with (
        open_router(router_side) as router,
        open_session(agent_side) as publisher,
        open_session(agent_side) as subscriber,
    ):
        assert list(publisher.info.routers_zid()) == [router.zid()]
        assert delivers(publisher, subscriber, b"agent to agent over tls")
        assert delivers(publisher, router, b"agent to router over tls")
        assert delivers(router, subscriber, b"router to agent over tls")


def test_tls_agent_refuses_a_router_its_ca_did_not_sign(pki: Path, tls_endpoint: str) -> None:
    router_side = tls_deployment(pki, tls_endpoint, listen_certificate="router.pem", listen_private_key="router.key")
    with open_router(router_side) as router:
        with pytest.raises(SessionError, match="cannot open zenoh session"):
            open_session(tls_deployment(pki, tls_endpoint, root_ca_certificate="other-ca.pem"))
        with pytest.raises(SessionError, match="cannot open zenoh session"):
            open_session(tls_deployment(pki, tls_endpoint))
        with open_session(tls_deployment(pki, tls_endpoint, root_ca_certificate="ca.pem")) as agent:
            assert delivers(agent, router, b"the right ca still gets through")


# ---------------------------------------------------------------- mTLS: the router verifies the agents too


def mtls_room(pki: Path, endpoint: str) -> Deployment:
    """One ``[zenoh.tls]`` table that both the router and the agents of the room use."""
    return tls_deployment(
        pki,
        endpoint,
        root_ca_certificate="ca.pem",
        listen_certificate="router.pem",
        listen_private_key="router.key",
        connect_certificate="agent.pem",
        connect_private_key="agent.key",
        enable_mtls=True,
    )


def test_mtls_agent_presenting_its_certificate_exchanges_data(pki: Path, tls_endpoint: str) -> None:
    room = mtls_room(pki, tls_endpoint)
    with open_router(room) as router, open_session(room) as publisher, open_session(room) as subscriber:
        assert delivers(publisher, subscriber, b"agent to agent over mtls")
        assert delivers(publisher, router, b"agent to router over mtls")


def test_mtls_agent_without_a_certificate_is_refused(pki: Path, tls_endpoint: str) -> None:
    room = mtls_room(pki, tls_endpoint)
    without_certificate = (
        tls_deployment(pki, tls_endpoint, root_ca_certificate="ca.pem", enable_mtls=True),
        tls_deployment(pki, tls_endpoint, root_ca_certificate="ca.pem"),
    )
    with open_router(room) as router:
        for deployment in without_certificate:
            with pytest.raises(SessionError, match="cannot open zenoh session"):
                open_session(deployment)
        with open_session(room) as agent:
            assert delivers(agent, router, b"a certified agent still gets through")


def test_mtls_router_refuses_a_certificate_from_another_ca(pki: Path, tls_endpoint: str) -> None:
    intruder = tls_deployment(
        pki,
        tls_endpoint,
        root_ca_certificate="ca.pem",
        connect_certificate="intruder.pem",
        connect_private_key="intruder.key",
        enable_mtls=True,
    )
    room = mtls_room(pki, tls_endpoint)
    with open_router(room) as router:
        with pytest.raises(SessionError, match="cannot open zenoh session"):
            open_session(intruder)
        with open_session(room) as agent:
            assert delivers(agent, router, b"the room's own certificate still gets through")
