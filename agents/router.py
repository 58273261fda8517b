"""The room's Zenoh router, run in-process."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable, Sequence

import zenoh

from roomsense.protocol.deployment import Deployment

from .session import SessionError, router_config, run_until_signal


def router_endpoints(deployment: Deployment | None = None, *, listen: Sequence[str] | None = None) -> list[str]:
    """The endpoints a router for this deployment listens on."""
    return json.loads(router_config(deployment, listen=listen).get_json("listen/endpoints"))


def open_router(deployment: Deployment | None = None, *, listen: Sequence[str] | None = None) -> zenoh.Session:
    """Open a router session on the deployment's ``zenoh.router_listen`` (or ``listen``); the caller closes it."""
    try:
        return zenoh.open(router_config(deployment, listen=listen))
    except Exception as exc:
        endpoints = ", ".join(router_endpoints(deployment, listen=listen))
        raise SessionError(f"cannot start the zenoh router on {endpoints}: {exc}") from exc


def serve_router(
    deployment: Deployment | None = None,
    *,
    listen: Sequence[str] | None = None,
    stop: threading.Event | None = None,
    on_ready: Callable[[zenoh.Session], None] | None = None,
) -> None:
    """Run a router until SIGINT/SIGTERM (or until ``stop`` is set)."""
    stop = stop or threading.Event()
    with open_router(deployment, listen=listen) as router:
        if on_ready is not None:
            on_ready(router)
        run_until_signal(stop)
