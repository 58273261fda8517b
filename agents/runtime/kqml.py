"""KQML inside an agent process: the facilitator on a thread of its own, and tells to a remote facilitator.

:class:`~roomsense.kqml.server.KqmlServerThread` is the one runner of the KQML
server outside asyncio programs; :func:`serve_kqml` starts it with a
deployment's ``[kqml]`` settings and turns a failure into an error that names
the address and the remedy. :class:`KqmlTeller` tells facts to a facilitator at
``HOST:PORT`` without ever blocking its caller.
"""

from __future__ import annotations

import errno
from typing import Any

from roomsense.kqml.errors import KqmlError
from roomsense.kqml.provider import ContextProvider
from roomsense.kqml.reporter import KqmlReporter
from roomsense.kqml.server import KqmlServerThread
from roomsense.protocol.deployment import Deployment

from .endpoints import parse_host_port, read_secret
from .errors import AgentError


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
    try:
        server = KqmlServerThread(
            provider, host=host, port=port, secret=kqml_secret(deployment), idle_timeout=settings.idle_timeout_s
        )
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


class KqmlTeller:
    """Tells facts to the KQML agent at ``HOST:PORT`` as ``sender``, from a thread of its own (see ``KqmlReporter``)."""

    def __init__(self, target: str, sender: str, *, secret: str | None = None, what: str = "KQML target") -> None:
        host, port = parse_host_port(target, what=what, default_host="127.0.0.1")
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
