"""``roomsense router``: one Zenoh router of a room, or of a building.

For a building's deployment, ``--room R`` runs room R's router (linked to the building router, or
to the room's ``router_links``) and no ``--room`` the building router; the links are retried until
the routers they name are up, so the routers of a building start in any order, on any hosts.
"""

from __future__ import annotations

import argparse

import zenoh

from roomsense.agents.runtime import UsageError, router_endpoints, serve_router
from roomsense.agents.runtime.deployment import load_deployment, locate_deployment
from roomsense.agents.runtime.router import router_links
from roomsense.protocol.building import BUILDING_ROOM, is_building
from roomsense.protocol.deployment import Deployment

from .command import Command, add_deployment_flag


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.add_argument(
        "--listen", "-l", action="append", metavar="ENDPOINT", help="listen endpoint (default: zenoh.router_listen)"
    )


def router_deployment(args: argparse.Namespace) -> Deployment:
    """The deployment whose router runs: a room's, or in a building without ``--room`` the building's."""
    room = getattr(args, "room", None)
    if not room and is_building(locate_deployment(getattr(args, "deployment", None)).read_bytes()):
        room = BUILDING_ROOM
    return load_deployment(getattr(args, "deployment", None), room=room)


def describe_router(deployment: Deployment, router: zenoh.Session, listen: list[str]) -> str:
    """``roomsense router <zid> of lab/smart-room on …, linked to …`` — what a router says when it runs."""
    whose = "the building" if deployment.room == BUILDING_ROOM else f"room {deployment.room}"
    text = f"roomsense router {router.zid()} of {whose} ({deployment.site}) on {', '.join(listen)}"
    links = router_links(deployment)
    if links:
        text += f", linked to {', '.join(links)} (retried until they answer)"
    return text


def _run(args: argparse.Namespace) -> int:
    deployment = router_deployment(args)
    listen = router_endpoints(deployment, listen=args.listen)
    if not listen:
        raise UsageError(
            f"the {deployment.keys.prefix} deployment names no router endpoints (zenoh.router_listen): "
            "give them with --listen ENDPOINT or in the deployment.toml"
        )
    serve_router(
        deployment,
        listen=args.listen,
        on_ready=lambda router: print(f"{describe_router(deployment, router, listen)} (Ctrl-C stops)", flush=True),
    )
    return 0


COMMANDS = [
    Command(
        path=("router",),
        help="run a Zenoh router (a room's, or a building's with its links) until Ctrl-C/SIGTERM",
        configure=_configure,
        run=_run,
        examples=(
            "roomsense router -d deployments/smart-room",
            "roomsense router -d deployments/building                   # the building router",
            "roomsense router -d deployments/building --room smart-room # a room's, linked to the building's",
        ),
    )
]
