"""A deployment's ``[zenoh]`` table (plus command-line overrides) as a ``zenoh.Config``.

Zenoh rules encoded here: multicast scouting is off and ``scouting/delay`` is 0
unless the deployment turns scouting on; clients retry their router from 0.2 s,
doubling to 2 s; TLS files and the user/password dictionary are paths relative
to the deployment's folder.

A deployment in the secure profile (:mod:`.identity`) gets its TLS and user/password settings from
its credentials folder instead of ``[zenoh.tls]``/``[zenoh.auth]``: a session authenticates as its
agent's own identity (``as_agent``: kind and id; none is an app's), a router listens with TLS only,
checks every identity's password and runs the building's access control.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import zenoh

from roomsense.protocol.deployment import Deployment, ZenohConfig
from roomsense.protocol.security import access_control

from .errors import SessionError
from .identity import Agent, SecureProfile, own_identity, router_name, secure_profile

RECONNECT = {"period_init_ms": 200, "period_max_ms": 2000, "period_increase_factor": 2}
"""How fast a client retries its router after losing it: from 0.2 s, doubling, at most every 2 s."""

_TLS_FILES = (
    "root_ca_certificate",
    "listen_certificate",
    "listen_private_key",
    "connect_certificate",
    "connect_private_key",
)


def _insert(conf: zenoh.Config, path: str, value: Any) -> None:
    try:
        conf.insert_json5(path, json.dumps(value))
    except Exception as exc:  # zenoh raises its own ZError for a bad value
        raise SessionError(f"zenoh config {path} = {value!r} rejected: {exc}") from exc


def _resolve(deployment: Deployment | None, path: str) -> str:
    if not path:
        return path
    return str(deployment.resolve(path)) if deployment is not None else path


def zenoh_config(
    deployment: Deployment | None = None,
    *,
    mode: str | None = None,
    connect: Sequence[str] | None = None,
    listen: Sequence[str] | None = None,
    config_file: str | None = None,
    as_agent: Agent | None = None,
) -> zenoh.Config:
    """A ``zenoh.Config`` from the deployment's ``[zenoh]`` table; explicit arguments win.

    With a config file (argument or ``zenoh.config_file``), the file is the
    base and only ``mode``/``connect``/``listen`` given here are applied on
    top: the file is authoritative for everything else (TLS, ACLs, scouting)
    except in the secure profile, whose settings are applied last. ``as_agent``
    (kind, id) is whose identity a secure deployment's session takes.
    """
    conf = _base_config(deployment, mode=mode, connect=connect, listen=listen, config_file=config_file)
    profile = secure_profile(deployment)
    if profile is not None and deployment is not None:
        if _get(conf, "mode") == "router":
            _secure_router(conf, profile, deployment)
        else:
            _secure_session(conf, profile, own_identity(deployment, as_agent))
    return conf


def _get(conf: zenoh.Config, path: str) -> Any:
    return json.loads(conf.get_json(path))


def _tls_only(conf: zenoh.Config, path: str, what: str, profile: SecureProfile) -> None:
    plain = [e for e in (_get(conf, path) or []) if not str(e).startswith(("tls/", "quic/"))]
    if plain:
        raise SessionError(
            f"{what} {', '.join(plain)} is not TLS, and {profile.folder} is in the secure profile "
            "(security.toml): use tls/HOST:PORT endpoints (in deployment.toml, or with --connect/--listen)"
        )


def _secure_session(conf: zenoh.Config, profile: SecureProfile, name: str) -> None:
    """A client's (or peer's) secure settings: TLS to the deployment's CA only, and identity ``name``'s password."""
    _tls_only(conf, "connect/endpoints", "connect endpoint", profile)
    _tls_only(conf, "listen/endpoints", "listen endpoint", profile)
    profile.require(profile.store.ca_certificate)
    password = profile.password(name)
    _insert(conf, "transport/link/tls/root_ca_certificate", str(profile.store.ca_certificate))
    _insert(conf, "transport/auth/usrpwd/user", name)
    _insert(conf, "transport/auth/usrpwd/password", password)


def _secure_router(conf: zenoh.Config, profile: SecureProfile, deployment: Deployment) -> None:
    """A router's: TLS listeners with its certificate, every identity's password checked, the access control."""
    name = router_name(deployment)
    _tls_only(conf, "listen/endpoints", f"router {name} listen endpoint", profile)
    _tls_only(conf, "connect/endpoints", f"router {name} link", profile)
    store = profile.store
    certificate, key = store.certificate(name), store.private_key(name)
    profile.require(store.ca_certificate, certificate, key, store.users)
    _insert(conf, "transport/link/tls/root_ca_certificate", str(store.ca_certificate))
    _insert(conf, "transport/link/tls/listen_certificate", str(certificate))
    _insert(conf, "transport/link/tls/listen_private_key", str(key))
    _insert(conf, "transport/auth/usrpwd/user", name)
    _insert(conf, "transport/auth/usrpwd/password", profile.password(name))
    _insert(conf, "transport/auth/usrpwd/dictionary_file", str(store.users))
    _insert(conf, "access_control", access_control(profile.building, profile.security))


def _base_config(
    deployment: Deployment | None,
    *,
    mode: str | None,
    connect: Sequence[str] | None,
    listen: Sequence[str] | None,
    config_file: str | None,
) -> zenoh.Config:
    settings = deployment.zenoh if deployment is not None else ZenohConfig()
    file = config_file or _resolve(deployment, settings.config_file)
    if file:
        try:
            conf = zenoh.Config.from_file(str(file))
        except Exception as exc:
            raise SessionError(f"cannot load zenoh config file {file}: {exc}") from exc
        if mode:
            _insert(conf, "mode", mode)
        if connect is not None:
            _insert(conf, "connect/endpoints", list(connect))
        if listen is not None:
            _insert(conf, "listen/endpoints", list(listen))
        return conf

    conf = zenoh.Config()
    _insert(conf, "mode", mode or settings.mode)
    _insert(conf, "connect/endpoints", list(settings.connect if connect is None else connect))
    _insert(conf, "listen/endpoints", list(settings.listen if listen is None else listen))
    _insert(conf, "scouting/multicast/enabled", settings.multicast_scouting)
    _insert(conf, "scouting/delay", 0)
    _insert(conf, "connect/retry", RECONNECT)
    if deployment is not None:
        _insert(conf, "transport/link/rx/max_message_size", deployment.validation.max_message_bytes)
    tls = settings.tls
    if tls is not None:
        for name in _TLS_FILES:
            value = getattr(tls, name)
            if value:
                _insert(conf, f"transport/link/tls/{name}", _resolve(deployment, value))
        if tls.enable_mtls:
            _insert(conf, "transport/link/tls/enable_mtls", True)
    auth = settings.auth
    if auth is not None:
        if auth.user:
            _insert(conf, "transport/auth/usrpwd/user", auth.user)
        if auth.password:
            _insert(conf, "transport/auth/usrpwd/password", auth.password)
        if auth.dictionary_file:
            _insert(conf, "transport/auth/usrpwd/dictionary_file", _resolve(deployment, auth.dictionary_file))
    return conf


def router_config(deployment: Deployment | None = None, *, listen: Sequence[str] | None = None) -> zenoh.Config:
    """The room router's config: mode ``router`` on ``zenoh.router_listen`` (or ``listen``), connecting to the
    routers of ``zenoh.router_connect`` (none in a single room; a building's router for a building's room)."""
    settings = deployment.zenoh if deployment is not None else ZenohConfig()
    return zenoh_config(
        deployment,
        mode="router",
        connect=list(settings.router_connect),
        listen=list(settings.router_listen if listen is None else listen),
    )
