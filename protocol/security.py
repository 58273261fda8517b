"""The secure profile: who may speak on a building's bus, and Zenoh's access control that says so.

A deployment's folder may hold ``security.toml`` beside its ``deployment.toml``::

    profile = "secure"                 # "open" (the default) or "secure"
    credentials = "var/credentials"    # where `roomsense credentials` writes, relative to the folder
    apps = ["operator", "dashboard"]   # app identities: they may subscribe and query, nothing else

In the secure profile every agent, router and app has an identity of its own: a name, a password
(Zenoh user/password over TLS, and the same pair at the KQML facilitator) and what it may publish.
:func:`identities` lists them from a :class:`~.building.Building` (a single room is a building of one
room); :func:`identity_name` is how an agent finds its own from its room, kind and id;
:func:`access_control` is the ``access_control`` section every router of the building runs with
(``default_permission: "deny"``; Zenoh cannot change it at run time, so it is made from the
deployment when the router opens). This module only decodes text and computes; reading and writing
files is :mod:`roomsense.agents.runtime.identity`'s and :mod:`roomsense.agents.runtime.credentials`'.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import msgspec

from .building import BUILDING_ROOM, Building
from .configbase import ConfigStruct
from .deployment import with_hint
from .errors import ConfigError
from .keys import check_chunk

SECURITY_FILE = "security.toml"

READ = ("declare_subscriber", "query", "liveliness_query", "declare_liveliness_subscriber")
"""What every identity may send to a router: subscriptions and queries (apps may do nothing more)."""
RECEIVE = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)
"""What a router may send to any identity of the site (samples, replies, tokens, declarations)."""
PUBLISH = ("put", "delete")
SERVE = ("declare_queryable", "reply")
TOKEN = ("liveliness_token",)


class SecurityConfig(ConfigStruct, frozen=True):
    """A deployment's ``security.toml``."""

    profile: Literal["open", "secure"] = "open"
    credentials: str = "var/credentials"
    """The folder of the CA, the certificates and the passwords, relative to the deployment's folder."""
    apps: tuple[str, ...] = ("operator",)
    """App identities (``app.<name>``): subscribe and query only. The first is the CLI's by default."""
    hosts: tuple[str, ...] = ()
    """Host names or addresses the servers' certificates name besides their endpoints' (a router's DNS name)."""
    certificate_days: int = 365

    @property
    def secure(self) -> bool:
        return self.profile == "secure"


OPEN = SecurityConfig()
"""A deployment without ``security.toml``: the open room."""


def parse_security(raw: bytes | str, *, source: str = SECURITY_FILE) -> SecurityConfig:
    """Decode and check ``security.toml``; errors carry ``source`` and the field path."""
    try:
        config = msgspec.toml.decode(raw, type=SecurityConfig)
    except msgspec.ValidationError as exc:
        message, at, path = str(exc).partition(" - at `")
        path = path.rstrip("`") if at else "$"
        if path == "$.profile":
            message += ' (a profile is "open" or "secure")'
        raise ConfigError(with_hint(message, path, SecurityConfig), source=source, path=path) from None
    except msgspec.DecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", source=source) from None
    for i, app in enumerate(config.apps):
        try:
            check_chunk(app, "app name")
        except ValueError as exc:
            raise ConfigError(str(exc), source=source, path=f"$.apps[{i}]") from None
    if config.secure and not config.apps:
        raise ConfigError(
            "the secure profile needs at least one app identity (the CLI's)", source=source, path="$.apps"
        )
    if config.certificate_days < 1:
        raise ConfigError(f"must be >= 1, got {config.certificate_days}", source=source, path="$.certificate_days")
    return config


# ---------------------------------------------------------------- identities


@dataclass(frozen=True)
class Grant:
    """Message kinds an identity may send on key expressions."""

    messages: tuple[str, ...]
    key_exprs: tuple[str, ...]


@dataclass(frozen=True)
class Identity:
    """One speaker of the building: an agent, a router, an app or a KQML reporter."""

    name: str
    """Its Zenoh user name and its KQML name (``object.tv``, ``context.hall``, ``app.operator``)."""
    kind: str
    """``object``, ``context``, ``history``, ``floor``, ``terminal``, ``location``, ``building``, ``web``,
    ``router``, ``app``, ``reporter``."""
    room: str
    """The room it belongs to (``building`` for the building's own)."""
    grants: tuple[Grant, ...] = field(default=())
    """What it may send beyond :data:`READ` (routers: everything)."""

    @property
    def zenoh(self) -> bool:
        """Whether it opens Zenoh sessions (a KQML reporter only speaks KQML)."""
        return self.kind != "reporter"

    @property
    def server(self) -> bool:
        """Whether it needs a server certificate (routers; facilitators are the context agents' and building's)."""
        return self.kind == "router"


def identity_name(kind: str, agent_id: str, room: str) -> str:
    """The identity of an agent of ``kind`` and ``agent_id`` in ``room`` (``building`` for the building's).

    Objects and terminals are named by their id (unique in a building: they move between rooms),
    floors by room and id, every other agent by its room.
    """
    if kind == "reporter":  # a KQML agent's identity is its KQML name, the one its objects' kqml_reporter says
        return agent_id
    if kind in ("object", "terminal", "app"):
        return f"{kind}.{agent_id}"
    if kind == "floor":
        return f"floor.{room}.{agent_id}"
    return f"{kind}.{room}"


def app_identity(name: str) -> str:
    return f"app.{name}"


def router_identity(room: str) -> str:
    return f"router.{room}"


def identities(building: Building, security: SecurityConfig) -> tuple[Identity, ...]:
    """Every identity of the building: its routers, each room's agents, the building's agents, the apps."""
    s = building.site
    out: list[Identity] = []
    seen: dict[str, str] = {}

    def add(identity: Identity, where: str) -> None:
        if identity.name in seen:
            raise ConfigError(f"identity {identity.name!r} of {where} is {seen[identity.name]}'s already")
        seen[identity.name] = where
        out.append(identity)

    def object_grants(object_id: str) -> tuple[Grant, ...]:
        return (
            Grant(PUBLISH + SERVE, (f"{s}/*/objects/{object_id}/**",)),
            Grant(TOKEN, (f"{s}/*/agents/object/{object_id}",)),
        )

    add(Identity(router_identity(BUILDING_ROOM), "router", BUILDING_ROOM), "the building router")
    for room in building.rooms:
        r = room.id
        add(Identity(router_identity(r), "router", r), f"room {r}'s router")
        reported = tuple(obj for obj in room.objects if obj.kqml_reporter)
        context_grants = [
            Grant(PUBLISH + SERVE, (f"{s}/{r}/context/**",)),
            Grant(TOKEN, (f"{s}/{r}/agents/context/*",)),
        ]
        for obj in reported:  # the context agent publishes what these objects' KQML reporters tell
            context_grants += object_grants(obj.id)
        add(Identity(identity_name("context", "", r), "context", r, tuple(context_grants)), f"room {r}'s context")
        if room.history is not None:
            add(
                Identity(
                    identity_name("history", "", r),
                    "history",
                    r,
                    (Grant(PUBLISH + SERVE, (f"{s}/{r}/history/**",)), Grant(TOKEN, (f"{s}/{r}/agents/history/*",))),
                ),
                f"room {r}'s history store",
            )
        for obj in room.objects:
            identity = Identity(identity_name("object", obj.id, r), "object", r, object_grants(obj.id))
            add(identity, f"object {obj.id}")
            if obj.kqml_reporter and obj.kqml_reporter not in seen:  # one reporter may tell for several objects
                add(Identity(identity_name("reporter", obj.kqml_reporter, r), "reporter", r), f"object {obj.id}")
        for floor in room.floors:
            add(
                Identity(
                    identity_name("floor", floor.id, r),
                    "floor",
                    r,
                    (
                        Grant(PUBLISH + SERVE, (f"{s}/{r}/floor/{floor.id}/**",)),
                        Grant(TOKEN, (f"{s}/{r}/agents/floor/{floor.id}",)),
                    ),
                ),
                f"room {r}'s floor {floor.id}",
            )
        if room.terminals or room.tag_grids:
            terminals = tuple(f"{s}/*/objects/{t.id}/**" for t in room.terminals)
            add(
                Identity(
                    identity_name("location", "", r),
                    "location",
                    r,
                    (
                        Grant(PUBLISH + SERVE, (f"{s}/{r}/location/**",)),
                        *((Grant(PUBLISH, terminals),) if terminals else ()),
                        Grant(TOKEN, (f"{s}/{r}/agents/location/*",)),
                    ),
                ),
                f"room {r}'s location server",
            )
        for terminal in room.terminals:
            add(
                Identity(
                    identity_name("terminal", terminal.id, r),
                    "terminal",
                    r,
                    (
                        Grant(PUBLISH, (f"{s}/*/location/{terminal.id}/taglist",)),
                        Grant(TOKEN, (f"{s}/*/agents/terminal/{terminal.id}",)),
                    ),
                ),
                f"terminal {terminal.id}",
            )
    b = BUILDING_ROOM
    add(
        Identity(
            identity_name("history", "", b),
            "history",
            b,
            (
                Grant(PUBLISH + SERVE, (f"{s}/*/history/**",)),
                Grant(TOKEN, (f"{s}/*/agents/history/*",)),
            ),
        ),
        "the building's history store",
    )
    add(
        Identity(
            identity_name("building", "", b),
            "building",
            b,
            (Grant(PUBLISH + SERVE, (f"{s}/{b}/**",)), Grant(TOKEN, (f"{s}/{b}/agents/**",))),
        ),
        "the building's context",
    )
    for page in (*(r.id for r in building.rooms), b):  # a room's page and the building's read all, say they run
        add(
            Identity(identity_name("web", "", page), "web", page, (Grant(TOKEN, (f"{s}/{page}/agents/web/*",)),)),
            f"the page of {page}",
        )
    for app in security.apps:
        add(Identity(app_identity(app), "app", b), f"app {app}")
    return tuple(out)


def find_identity(found: tuple[Identity, ...], name: str, *, source: str = "") -> Identity:
    """The identity called ``name``; a :class:`ConfigError` lists the known ones otherwise."""
    for identity in found:
        if identity.name == name:
            return identity
    known = ", ".join(i.name for i in found)
    raise ConfigError(f"no identity {name!r} in the secure profile (its identities: {known})", source=source)


# ---------------------------------------------------------------- Zenoh's access control


def access_control(building: Building, security: SecurityConfig) -> dict[str, Any]:
    """The ``access_control`` section of every router of the building: deny unless granted.

    Every identity may subscribe and query the site (:data:`READ`) and receive everything of it
    (:data:`RECEIVE`); agents may publish, serve and hold tokens only where their grants say; routers
    (a room router's link to the building router) may send and receive everything.
    """
    s = building.site
    found = [i for i in identities(building, security) if i.zenoh]
    rules: list[dict[str, Any]] = [
        {"id": "read", "permission": "allow", "flows": ["ingress"], "messages": list(READ), "key_exprs": [f"{s}/**"]},
        {
            "id": "receive",
            "permission": "allow",
            "flows": ["egress"],
            "messages": list(RECEIVE),
            "key_exprs": [f"{s}/**"],
        },
        {
            "id": "routers",
            "permission": "allow",
            "flows": ["ingress", "egress"],
            "messages": list(RECEIVE),
            "key_exprs": ["**"],
        },
    ]
    routers = [i.name for i in found if i.kind == "router"]
    subjects: list[dict[str, Any]] = [{"id": i.name, "usernames": [i.name]} for i in found]
    # The router a link was opened to presents no user name, only its certificate: its common name says who it is.
    subjects.append({"id": "router certificates", "cert_common_names": routers})
    policies: list[dict[str, Any]] = [
        {"id": "everyone", "rules": ["read", "receive"], "subjects": [i.name for i in found if i.kind != "router"]},
        {"id": "routers", "rules": ["routers"], "subjects": [*routers, "router certificates"]},
    ]
    for identity in found:
        if identity.kind == "router" or not identity.grants:
            continue
        ids = []
        for n, grant in enumerate(identity.grants):
            rule_id = f"{identity.name}#{n}"
            rules.append(
                {
                    "id": rule_id,
                    "permission": "allow",
                    "flows": ["ingress"],
                    "messages": list(grant.messages),
                    "key_exprs": list(grant.key_exprs),
                }
            )
            ids.append(rule_id)
        policies.append({"id": identity.name, "rules": ids, "subjects": [identity.name]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


# ---------------------------------------------------------------- servers and their certificates


@dataclass(frozen=True)
class Server:
    """A server clients verify by its certificate: a router, or a KQML facilitator."""

    name: str
    """``router.<room>`` / ``kqml.<room>`` (``building`` for the building's)."""
    hosts: tuple[str, ...]
    """The names and addresses its certificate names (its endpoints' hosts, ``localhost``, ``127.0.0.1``)."""


def endpoint_host(endpoint: str) -> str:
    """The host of a Zenoh endpoint (``tls/127.0.1.1:7447`` → ``127.0.1.1``, ``tls/[::1]:7447`` → ``::1``)."""
    address = endpoint.partition("/")[2] or endpoint
    address = address.split("#", 1)[0].split("?", 1)[0]
    host = address.rpartition(":")[0] if ":" in address else address
    return host[1:-1] if host.startswith("[") and host.endswith("]") else host


def kqml_server_name(room: str) -> str:
    return f"kqml.{room}"


def servers(building: Building, security: SecurityConfig) -> tuple[Server, ...]:
    """The building router, every room's router and every enabled KQML facilitator, with their hosts."""
    base = ("localhost", "127.0.0.1", *security.hosts)

    def hosts(*groups: tuple[str, ...]) -> tuple[str, ...]:
        named = [h for group in groups for h in group if h and h not in ("0.0.0.0", "::", "[::]")]
        return tuple(dict.fromkeys((*named, *base)))

    z = building.zenoh
    found = [
        Server(
            router_identity(BUILDING_ROOM),
            hosts(tuple(endpoint_host(e) for e in (*z.router_listen, *z.connect))),
        )
    ]
    if building.kqml.enabled:
        found.append(Server(kqml_server_name(BUILDING_ROOM), hosts((building.kqml.host,))))
    for room in building.rooms:
        found.append(
            Server(
                router_identity(room.id),
                hosts(tuple(endpoint_host(e) for e in (*room.router_listen, *room.connect))),
            )
        )
        if room.kqml.enabled:
            found.append(Server(kqml_server_name(room.id), hosts((room.kqml.host,))))
    return tuple(found)
