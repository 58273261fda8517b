"""KQML inside an agent process: the facilitator on a thread of its own, and tells to a remote facilitator.

:class:`~roomsense.kqml.server.KqmlServerThread` is the one runner of the KQML
server outside asyncio programs; :func:`serve_kqml` starts it with a
deployment's ``[kqml]`` settings and turns a failure into an error that names
the address and the remedy. :class:`KqmlTeller` tells facts to a facilitator at
``HOST:PORT`` without ever blocking its caller.

In the secure profile (:mod:`.identity`) the facilitator speaks TLS with its room's certificate
(``kqml.<room>``) and takes per-agent credentials (every identity's own password, ``users.txt``)
instead of the room's shared secret; :func:`kqml_client_options` gives a client (an agent by its kind
and id, or an app) its TLS context, user and password.
"""

from __future__ import annotations

import errno
from collections.abc import Mapping
from typing import Any

from roomsense.kqml.errors import KqmlError
from roomsense.kqml.provider import ContextProvider
from roomsense.kqml.reporter import KqmlReporter
from roomsense.kqml.server import KqmlServerThread
from roomsense.protocol.deployment import Deployment

from .endpoints import parse_host_port, read_secret
from .errors import AgentError
from .identity import Agent, kqml_client_context, kqml_name, kqml_server_context, own_identity, secure_profile


def kqml_secret(deployment: Deployment) -> str | None:
    """The room's shared KQML secret (``kqml.secret`` or the file ``kqml.secret_file``), or ``None``."""
    settings = deployment.kqml
    return read_secret(deployment, settings.secret, settings.secret_file, what="kqml.secret_file")


def serve_kqml(
    provider: ContextProvider, deployment: Deployment, *, host: str | None = None, port: int | None = None
) -> KqmlServerThread:
    """Start the facilitator and bridge on ``host:port`` (default: the deployment's ``[kqml]``); the caller stops it."""
    settings = deployment.kqml
    host = settings.host if host is None else host
    port = settings.port if port is None else port
    security: dict[str, Any] = {"secret": kqml_secret(deployment)}
    profile = secure_profile(deployment)
    if profile is not None:
        security = {
            "secret": None,
            "credentials": profile.users(),
            "ssl": kqml_server_context(profile, kqml_name(deployment)),
        }
    try:
        server = KqmlServerThread(provider, host=host, port=port, idle_timeout=settings.idle_timeout_s, **security)
        return server.start()
    except OSError as exc:
        remedy = (
            " (another room's context agent? give this one --kqml HOST:PORT or set [kqml] port)"
            if exc.errno == errno.EADDRINUSE
            else ""
        )
        raise AgentError(f"cannot serve KQML on {host}:{port}: {exc.strerror or exc}{remedy}") from None
    except KqmlError as exc:
        raise AgentError(f"cannot serve KQML on {host}:{port}: {exc}") from None


def kqml_client_options(deployment: Deployment, agent: Agent | None = None) -> Mapping[str, Any]:
    """What a KQML client of ``deployment``'s facilitator needs to be let in: ``secret`` (the room's shared
    secret, or in the secure profile the identity's own password), and in the secure profile ``user`` (the
    identity of ``agent``, kind and id; none is an app's) and ``ssl`` (TLS to the deployment's CA).

    The keywords are :class:`~roomsense.kqml.client.KqmlClient`'s; its ``name`` must be the ``user``.
    """
    profile = secure_profile(deployment)
    if profile is None:
        return {"secret": kqml_secret(deployment)}
    user = own_identity(deployment, agent)
    return {"secret": profile.password(user), "user": user, "ssl": kqml_client_context(profile)}


class KqmlTeller:
    """Tells facts to the KQML agent at ``HOST:PORT`` as ``sender``, from a thread of its own (see ``KqmlReporter``).

    With ``deployment`` and ``agent`` (kind, id) of a secure deployment it speaks TLS and authenticates as
    that agent's identity (which is then its sender); otherwise with ``secret``, the room's shared one.
    """

    def __init__(
        self,
        target: str,
        sender: str,
        *,
        secret: str | None = None,
        what: str = "KQML target",
        deployment: Deployment | None = None,
        agent: Agent | None = None,
    ) -> None:
        host, port = parse_host_port(target, what=what, default_host="127.0.0.1")
        profile = secure_profile(deployment)
        if profile is not None and deployment is not None:
            options = kqml_client_options(deployment, agent)
            self.reporter = KqmlReporter(
                host, port, options["user"], secret=options["secret"], user=options["user"], ssl_context=options["ssl"]
            )
        else:
            self.reporter = KqmlReporter(host, port, sender, secret=secret)
        self.told = 0

    def tell(self, fact: tuple[Any, ...]) -> None:
        self.reporter.report(fact)
        self.told += 1

    @property
    def dropped(self) -> int:
        return self.reporter.dropped

    def close(self) -> None:
        self.reporter.close()
