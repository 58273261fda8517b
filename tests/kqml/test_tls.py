"""The facilitator over TLS with per-agent credentials: who gets in, as whom, and who does not."""

from __future__ import annotations

import asyncio
import datetime
import ipaddress
import ssl
from collections.abc import Iterator
from functools import partial
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from roomsense.kqml.client import KqmlClient
from roomsense.kqml.errors import AuthenticationFailed, KqmlError, TransportError
from roomsense.kqml.memory import MemoryProvider
from roomsense.kqml.message import Performative
from roomsense.kqml.reporter import KqmlReporter
from roomsense.kqml.server import KqmlServerThread

from ..support.waiting import eventually
from .conftest import room_facts

HOST = "127.0.4.1"
"""The facilitator's 'host': a loopback address of its own, named in its certificate."""
USERS = {"app.operator": "operator-password", "stand-reporter": "reporter-password"}

wait_until = partial(eventually, timeout=10.0, interval=0.01)


def _certificate(
    subject: str, key: ec.EllipticCurvePrivateKey, issuer: x509.Certificate | None, signer: ec.EllipticCurvePrivateKey
) -> x509.Certificate:
    now = datetime.datetime.now(datetime.UTC)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)])
    builder = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name if issuer is None else issuer.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(x509.BasicConstraints(ca=issuer is None, path_length=None), critical=True)
    )
    if issuer is not None:
        builder = builder.add_extension(
            x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address(HOST))]), critical=False
        )
    return builder.sign(signer, hashes.SHA256())


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``ca.pem`` signs ``server.pem`` (for 127.0.4.1); ``other-ca.pem`` signs nothing we use."""
    folder = tmp_path_factory.mktemp("kqml-pki")
    ca_key, other_key, server_key = (ec.generate_private_key(ec.SECP256R1()) for _ in range(3))
    ca = _certificate("kqml test CA", ca_key, None, ca_key)
    other = _certificate("another CA", other_key, None, other_key)
    server = _certificate("kqml.hall", server_key, ca, ca_key)
    pem = serialization.Encoding.PEM
    (folder / "ca.pem").write_bytes(ca.public_bytes(pem))
    (folder / "other-ca.pem").write_bytes(other.public_bytes(pem))
    (folder / "server.pem").write_bytes(server.public_bytes(pem))
    (folder / "server.key").write_bytes(
        server_key.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    )
    return folder


def server_context(pki: Path) -> ssl.SSLContext:
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    context.load_cert_chain(pki / "server.pem", pki / "server.key")
    return context


def client_context(pki: Path, ca: str = "ca.pem") -> ssl.SSLContext:
    return ssl.create_default_context(cafile=str(pki / ca))


@pytest.fixture
def secure(pki: Path) -> Iterator[KqmlServerThread]:
    """A facilitator over TLS that takes per-agent credentials only, on a non-127.0.0.1 loopback address."""
    running = KqmlServerThread(room_facts(), host=HOST, port=0, ssl=server_context(pki), credentials=USERS).start()
    try:
        yield running
    finally:
        running.stop()


def run(coro: object) -> object:
    return asyncio.run(asyncio.wait_for(coro, 30))  # type: ignore[arg-type]


def test_an_agent_with_its_own_credentials_over_tls_is_answered(pki: Path, secure: KqmlServerThread) -> None:
    async def ask() -> object:
        async with KqmlClient(
            HOST, secure.port, name="app.operator", user="app.operator", secret=USERS["app.operator"],
            ssl=client_context(pki),
        ) as client:  # fmt: skip
            return await client.ask_one("(pose stand ?x ?y ?h)")

    assert run(ask()) == ("pose", "stand", 42.75, 35.6, 90.0)
    assert secure.server.stats.auth_failures == 0


def test_a_client_without_credentials_is_refused(pki: Path, secure: KqmlServerThread) -> None:
    async def ask(**options: object) -> object:
        async with KqmlClient(HOST, secure.port, name="intruder", ssl=client_context(pki), **options) as client:  # type: ignore[arg-type]
            return await client.ask_one("(pose stand ?x ?y ?h)")

    with pytest.raises(AuthenticationFailed, match="asks for credentials"):
        run(ask())
    with pytest.raises(KqmlError, match=r"authentication failed for app\.operator"):
        run(ask(user="app.operator", secret="a guess"))
    with pytest.raises(KqmlError, match="authentication failed"):
        run(ask(user="nobody", secret="x"))
    with pytest.raises(KqmlError, match="per-agent credentials"):
        run(ask(secret="a shared secret the facilitator does not take"))
    assert secure.server.stats.auth_failures == 4


def test_tls_is_required_and_the_facilitator_must_be_the_one_its_ca_signed(pki: Path, secure: KqmlServerThread) -> None:
    async def ask(**options: object) -> object:
        async with KqmlClient(
            HOST, secure.port, name="app.operator", user="app.operator", secret=USERS["app.operator"], timeout=2.0,
            **options,  # type: ignore[arg-type]
        ) as client:  # fmt: skip
            return await client.ask_one("(pose stand ?x ?y ?h)")

    with pytest.raises(TransportError, match="over plain TCP"):  # a TLS facilitator never answers clear text
        run(ask())
    with pytest.raises(TransportError, match="certificate verify failed"):
        run(ask(ssl=client_context(pki, "other-ca.pem")))


class Senders(MemoryProvider):
    """A fact store that remembers who told each fact."""

    def __init__(self) -> None:
        super().__init__(functional={"pose": 1})
        self.senders: list[str] = []

    async def tell(self, fact: tuple[object, ...], *, sender: str) -> None:
        self.senders.append(sender)
        await super().tell(fact, sender=sender)


def test_an_authenticated_agent_speaks_only_as_itself(pki: Path) -> None:
    provider = Senders()
    running = KqmlServerThread(provider, host=HOST, port=0, ssl=server_context(pki), credentials=USERS).start()

    async def spoof() -> Performative:
        async with KqmlClient(
            HOST, running.port, name=None, user="app.operator", secret=USERS["app.operator"], ssl=client_context(pki)
        ) as client:
            refused = await client.request(Performative("register", [(":name", "stand-reporter")]))
            told = Performative("tell", [(":sender", "stand-reporter"), (":content", ("pose", "stand", 1.0, 2.0, 0.0))])
            await client.request(told)
            return refused

    try:
        refused = run(spoof())
        assert isinstance(refused, Performative) and refused.name == "error"
        assert "app.operator may register only as app.operator, not as stand-reporter" in (
            refused.gets("comment") or ""
        )
        assert provider.senders == ["app.operator"]
        names = running.call(_registered(running))
        assert "stand-reporter" not in names
    finally:
        running.stop()


async def _registered(running: KqmlServerThread) -> list[str]:
    return running.server.facilitator.registered_names()


def test_a_reporter_tells_over_tls_with_its_own_credentials(pki: Path) -> None:
    provider = MemoryProvider(functional={"pose": 1})
    running = KqmlServerThread(provider, host=HOST, port=0, ssl=server_context(pki), credentials=USERS).start()
    try:
        with KqmlReporter(
            HOST, running.port, "stand-reporter", user="stand-reporter", secret=USERS["stand-reporter"],
            ssl_context=client_context(pki),
        ) as reporter:  # fmt: skip
            for x in range(20):
                reporter.report(("pose", "stand", float(x), 35.6, 90.0))
            assert wait_until(lambda: provider.all_facts("pose") == [("stand", 19.0, 35.6, 90.0)])
        assert reporter.sent == 20 and reporter.errors_received == 0
        with KqmlReporter(HOST, running.port, "stand-reporter", ssl_context=client_context(pki)) as anonymous:
            anonymous.report(("pose", "stand", 99.0, 35.6, 90.0))
            assert wait_until(lambda: running.server.stats.auth_failures >= 1)
        assert provider.all_facts("pose") == [("stand", 19.0, 35.6, 90.0)]
    finally:
        running.stop()
