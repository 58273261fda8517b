"""Who this process is on a secure deployment's bus, and where its credentials lie.

A deployment is secure when its folder's ``security.toml`` says ``profile = "secure"``
(:mod:`roomsense.protocol.security`). Its credentials are in one folder (``var/credentials`` by
default, made by ``roomsense credentials``)::

    ca.pem  ca.key                    the deployment's certificate authority
    users.txt                         name:password of every identity (the routers' and facilitators' list)
    identities/<name>.password        one identity's password: all an agent on another host needs, with ca.pem
    servers/<name>.pem  <name>.key    the routers' (router.<room>) and facilitators' (kqml.<room>) certificates

An agent finds its own identity from its deployment (its room), its kind and its id
(:func:`identity_name`); a router from its room; a command that is no agent (``watch``, ``query``,
``kqml``) is an app: ``$ROOMSENSE_IDENTITY`` if set, else the first app of ``security.toml``.
"""

from __future__ import annotations

import os
import ssl
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from roomsense.protocol.building import Building
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.errors import ConfigError
from roomsense.protocol.security import (
    OPEN,
    SECURITY_FILE,
    Identity,
    SecurityConfig,
    app_identity,
    find_identity,
    identities,
    identity_name,
    kqml_server_name,
    parse_security,
    router_identity,
)

from .deployment import load_building
from .errors import UsageError

IDENTITY_ENVIRONMENT = "ROOMSENSE_IDENTITY"
"""The identity a command that is no agent uses (an app's: ``app.<name>``); default: the first app."""

Agent = tuple[str, str]
"""An agent as the runtime names it: ``(kind, agent id)``."""


@dataclass(frozen=True)
class CredentialStore:
    """The files of a secure deployment's credentials folder (see the module's docstring)."""

    root: Path

    @property
    def ca_certificate(self) -> Path:
        return self.root / "ca.pem"

    @property
    def ca_key(self) -> Path:
        return self.root / "ca.key"

    @property
    def users(self) -> Path:
        return self.root / "users.txt"

    def password_file(self, name: str) -> Path:
        return self.root / "identities" / f"{name}.password"

    def certificate(self, name: str) -> Path:
        return self.root / "servers" / f"{name}.pem"

    def private_key(self, name: str) -> Path:
        return self.root / "servers" / f"{name}.key"


@dataclass(frozen=True)
class SecureProfile:
    """A secure deployment: its security settings, the building its identities come from, its credentials."""

    security: SecurityConfig
    building: Building
    store: CredentialStore
    folder: Path

    @property
    def identities(self) -> tuple[Identity, ...]:
        return identities(self.building, self.security)

    def identity(self, name: str) -> Identity:
        return find_identity(self.identities, name, source=str(self.folder / SECURITY_FILE))

    def password(self, name: str) -> str:
        """The password of identity ``name``; a missing file is an error that says how to make it."""
        self.identity(name)
        path = self.store.password_file(name)
        try:
            password = path.read_text().strip()
        except OSError as exc:
            raise UsageError(
                f"no credentials for {name}: cannot read {path} ({exc.strerror}); make them with "
                f"`roomsense credentials {self.folder}` (or copy that file and {self.store.ca_certificate.name} "
                "from the host where they were made)"
            ) from None
        if not password:
            raise UsageError(f"{path} is empty: make it again with `roomsense credentials {self.folder} --renew`")
        return password

    def users(self) -> dict[str, str]:
        """Every identity's name and password, from ``users.txt`` (what routers and facilitators check)."""
        path = self.store.users
        try:
            text = path.read_text()
        except OSError as exc:
            raise UsageError(
                f"cannot read the identities' list {path} ({exc.strerror}); make it with "
                f"`roomsense credentials {self.folder}`"
            ) from None
        users: dict[str, str] = {}
        for line in text.splitlines():
            name, sep, password = line.partition(":")
            if sep and name:
                users[name] = password
        return users

    def require(self, *paths: Path) -> None:
        """Fail, naming the file and the remedy, when one of ``paths`` is missing."""
        for path in paths:
            if not path.is_file():
                raise UsageError(
                    f"the secure profile needs {path}, which is missing: make it with `roomsense credentials "
                    f"{self.folder}`"
                )


def read_security(folder: str | Path) -> SecurityConfig:
    """A deployment folder's ``security.toml`` (the open profile when there is none)."""
    path = Path(folder) / SECURITY_FILE
    try:
        stamp = path.stat().st_mtime_ns
    except OSError:
        return OPEN
    return _read_security(str(path), stamp)


@lru_cache(maxsize=32)
def _read_security(path: str, _stamp: int) -> SecurityConfig:
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror}", source=path) from None
    return parse_security(raw, source=path)


def secure_profile(deployment: Deployment | None) -> SecureProfile | None:
    """The deployment's secure profile, or ``None`` for an open one (or a deployment given in code)."""
    if deployment is None or not deployment.root:
        return None
    folder = Path(deployment.root)
    security = read_security(folder)
    if not security.secure:
        return None
    building = load_building(folder)
    return SecureProfile(security, building, CredentialStore(folder / security.credentials), folder)


def own_identity(deployment: Deployment, agent: Agent | None) -> str:
    """The identity of ``agent`` (kind, id) of ``deployment``; ``None`` is a command's (an app's).

    ``$ROOMSENSE_IDENTITY`` names it when set (any identity of the deployment, so a test or an operator
    can act as one); otherwise an agent's is :func:`~roomsense.protocol.security.identity_name` and a
    command's the first app of ``security.toml``.
    """
    chosen = os.environ.get(IDENTITY_ENVIRONMENT, "")
    if chosen:
        return chosen
    if agent is None:
        profile = secure_profile(deployment)
        apps = profile.security.apps if profile is not None else ()
        return app_identity(apps[0]) if apps else app_identity("operator")
    kind, agent_id = agent
    return identity_name(kind, agent_id, deployment.room)


def router_name(deployment: Deployment) -> str:
    """The identity of the router of ``deployment``'s room (``router.building`` for the building's)."""
    return router_identity(deployment.room)


def kqml_name(deployment: Deployment) -> str:
    """The certificate name of the facilitator of ``deployment``'s room (``kqml.building`` for the building's)."""
    return kqml_server_name(deployment.room)


# ---------------------------------------------------------------- KQML over TLS


def kqml_server_context(profile: SecureProfile, name: str) -> ssl.SSLContext:
    """The TLS context of facilitator ``name`` (``kqml.<room>``): its certificate from the store."""
    certificate, key = profile.store.certificate(name), profile.store.private_key(name)
    profile.require(certificate, key)
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    context.load_cert_chain(certificate, key)
    return context


def kqml_client_context(profile: SecureProfile) -> ssl.SSLContext:
    """A client's TLS context: it trusts the deployment's CA only, and checks the facilitator's name."""
    profile.require(profile.store.ca_certificate)
    context = ssl.create_default_context(ssl.Purpose.SERVER_AUTH, cafile=str(profile.store.ca_certificate))
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    return context
