"""The room's Zenoh router, run in-process."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable, Sequence

import zenoh

from roomsense.protocol.deployment import Deployment

from .errors import SessionError
from .lifetime import run_until_signal
from .session import zenoh_reason
from .zenoh_config import router_config


def router_endpoints(deployment: Deployment | None = None, *, listen: Sequence[str] | None = None) -> list[str]:
    """The endpoints a router for this deployment listens on."""
    endpoints: list[str] = json.loads(router_config(deployment, listen=listen).get_json("listen/endpoints"))
    return endpoints


def open_router(deployment: Deployment | None = None, *, listen: Sequence[str] | None = None) -> zenoh.Session:
    """Open a router session on the deployment's ``zenoh.router_listen`` (or ``listen``); the caller closes it."""
    try:
        return zenoh.open(router_config(deployment, listen=listen))
    except Exception as exc:
        endpoints = ", ".join(f"`{endpoint}`" for endpoint in router_endpoints(deployment, listen=listen))
        reason = zenoh_reason(exc)
        if "Address already in use" in reason or "os error 98" in reason:
            raise SessionError(
                f"{endpoints} is taken (another room? use `--listen` for a router of this one, "
                "or `--connect` to use the router that runs there)"
            ) from None
        raise SessionError(f"cannot start the zenoh router on {endpoints}: {reason}") from None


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
