"""A room's (or a building's) Zenoh router, run in-process.

A router that names other routers (``zenoh.router_connect``: a building's room router names the
building router) links to them by Zenoh's own routing, and keeps trying: it opens at once even when
a router it links to is not up yet, never exits for a link that fails, and retries from 0.2 s,
doubling to 2 s, for as long as it runs; a link that drops later is retried the same way. So the
routers of a building start in any order, and a room router whose building router restarts links
again by itself.
"""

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

LINK_SETTINGS: dict[str, object] = {
    "connect/timeout_ms": -1,
    "connect/exit_on_failure": False,
    "connect/retry": {"period_init_ms": 200, "period_max_ms": 2000, "period_increase_factor": 2},
}
"""What a router needs for its links: no wait for them at open (-1: retry forever in the background),
no exit when one is not up, and the clients' retry pace."""


def linked_router_config(deployment: Deployment | None = None, *, listen: Sequence[str] | None = None) -> zenoh.Config:
    """:func:`~.zenoh_config.router_config` with :data:`LINK_SETTINGS` applied."""
    conf = router_config(deployment, listen=listen)
    for path, value in LINK_SETTINGS.items():
        try:
            conf.insert_json5(path, json.dumps(value))
        except Exception as exc:  # zenoh raises its own ZError for a bad value
            raise SessionError(f"zenoh config {path} = {value!r} rejected: {exc}") from exc
    return conf


def router_endpoints(deployment: Deployment | None = None, *, listen: Sequence[str] | None = None) -> list[str]:
    """The endpoints a router for this deployment listens on."""
    endpoints: list[str] = json.loads(router_config(deployment, listen=listen).get_json("listen/endpoints"))
    return endpoints


def router_links(deployment: Deployment | None = None) -> list[str]:
    """The routers a router for this deployment links to (``zenoh.router_connect``; none in a single room)."""
    links: list[str] = json.loads(router_config(deployment).get_json("connect/endpoints"))
    return links


def open_router(deployment: Deployment | None = None, *, listen: Sequence[str] | None = None) -> zenoh.Session:
    """Open a router session on the deployment's ``zenoh.router_listen`` (or ``listen``), linked to its
    ``zenoh.router_connect`` (retried in the background until they answer); the caller closes it."""
    try:
        return zenoh.open(linked_router_config(deployment, listen=listen))
    except SessionError:
        raise
    except Exception as exc:
        endpoints = ", ".join(f"`{endpoint}`" for endpoint in router_endpoints(deployment, listen=listen))
        reason = zenoh_reason(exc)
        if "Address already in use" in reason or "os error 98" in reason:
            raise SessionError(
                f"{endpoints} is taken (another room? use `--listen` for a router of this one, "
                "or `--connect` to use the router that runs there)"
            ) from None
        if "Cannot assign requested address" in reason or "os error 99" in reason:
            raise SessionError(
                f"cannot start the zenoh router on {endpoints}: no interface of this host has that address "
                "(router_listen in the deployment names this host's own addresses, or 0.0.0.0)"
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
