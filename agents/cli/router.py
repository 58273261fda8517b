"""``roomsense router``: the room's Zenoh router."""

from __future__ import annotations

import argparse

from roomsense.agents.runtime import router_endpoints, serve_router

from .command import Command, add_deployment_flag, deployment_of


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.add_argument(
        "--listen", "-l", action="append", metavar="ENDPOINT", help="listen endpoint (default: zenoh.router_listen)"
    )


def _run(args: argparse.Namespace) -> int:
    deployment = deployment_of(args)
    endpoints = ", ".join(router_endpoints(deployment, listen=args.listen))
    serve_router(
        deployment,
        listen=args.listen,
        on_ready=lambda router: print(f"roomsense router {router.zid()} on {endpoints} (Ctrl-C stops)", flush=True),
    )
    return 0


COMMANDS = [
    Command(path=("router",), help="run the room's Zenoh router until Ctrl-C/SIGTERM", configure=_configure, run=_run)
]
