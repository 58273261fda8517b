"""``roomsense web``: the room in the browser — a live map, time travel, the floor board and the terminals.

:func:`add_web_flags` and :func:`web_child` are how ``roomsense up`` starts the same command beside a room.
"""

from __future__ import annotations

import argparse
import importlib.util
import socket

from roomsense.agents.runtime import UsageError, run_agents
from roomsense.agents.runtime.deployment import load_building, locate_deployment
from roomsense.protocol.building import is_building, single_room_building
from roomsense.protocol.deployment import Deployment

from .command import Command, add_deployment_flag, add_duration_flag, add_zenoh_flags, deployment_of, zenoh_overrides


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.add_argument(
        "--host", help="the address to listen on (default: the deployment's [web] host, else 127.0.0.1)"
    )
    parser.add_argument(
        "--port", type=int, help="the HTTP port (default: the deployment's [web] port, else 8080; 0: any free one)"
    )
    parser.add_argument("--id", default="main", help="the web agent's id in its liveliness token (default main)")
    add_duration_flag(parser)
    add_zenoh_flags(parser)


def _run(args: argparse.Namespace) -> int:
    try:  # aiohttp is the `web` extra: imported when asked for
        from roomsense.agents.web.agent import WebAgent, web_address
    except ImportError as exc:
        raise UsageError(
            f"roomsense web needs aiohttp ({exc}): install the web extra, pip install 'roomsense[web]'"
        ) from None

    if is_building(locate_deployment(args.deployment).read_bytes()):
        building = load_building(args.deployment)
        deployment = building.site_view()
        single = False
    else:
        deployment = deployment_of(args)
        building = single_room_building(deployment)
        single = True
    host, port = web_address(deployment)
    agent = WebAgent(
        deployment,
        building,
        single=single,
        host=args.host or host,
        port=port if args.port is None else args.port,
        agent_id=args.id,
    )
    run_agents(agent, overrides=zenoh_overrides(args), duration_s=args.duration)
    return 0


DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080


def add_web_flags(parser: argparse.ArgumentParser) -> None:
    """``--web/--no-web`` and ``--web-port`` of a command that starts ``roomsense web`` beside a room."""
    parser.add_argument(
        "--web",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="serve the room's page (`roomsense web`) beside it (default: on; --no-web leaves it out)",
    )
    parser.add_argument(
        "--web-port",
        type=int,
        metavar="PORT",
        help=f"the page's HTTP port (default: the deployment's [web] port, else {DEFAULT_PORT}; 0: a free one)",
    )


def web_missing() -> str | None:
    """Why ``roomsense web`` cannot run here (its extra is not installed), or ``None``."""
    if importlib.util.find_spec("aiohttp") is None:
        return "roomsense web needs aiohttp: install the web extra, pip install 'roomsense[web]'"
    return None


def web_child(
    args: argparse.Namespace, deployment: Deployment, where: list[str], *, verbose: int = 0
) -> tuple[list[str], str] | None:
    """The ``roomsense`` arguments of ``roomsense web`` as a child, and the URL it serves; ``None`` with ``--no-web``.

    ``where`` names the deployment and the router (``--deployment DIR [--connect E]``); ``deployment`` is the one
    whose ``[web]`` gives the address. Port 0 picks a free port now, so the URL can be said before the child runs.
    """
    if not getattr(args, "web", True):
        return None
    settings = getattr(deployment, "web", None)
    host = str(getattr(settings, "host", None) or DEFAULT_HOST)
    port = getattr(args, "web_port", None)
    if port is None:
        port = int(getattr(settings, "port", DEFAULT_PORT))
    if port == 0:
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
            probe.bind((host, 0))
            port = int(probe.getsockname()[1])
    shown = DEFAULT_HOST if host in ("0.0.0.0", "::", "") else host
    loud = ["-v"] * max(verbose, 1)
    return [*loud, "web", *where, "--host", host, "--port", str(port)], f"http://{shown}:{port}/"


COMMANDS = [
    Command(
        path=("web",),
        help="serve the room's live map, time travel, floor board and terminals in the browser",
        configure=_configure,
        run=_run,
        examples=(
            "roomsense web                                  # http://127.0.0.1:8080/",
            "roomsense web -d deployments/e-playground --port 8081",
            "roomsense web -d deployments/building",
        ),
    )
]
