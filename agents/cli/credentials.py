"""``roomsense credentials``: the CA, certificates and passwords of a secure deployment."""

from __future__ import annotations

import argparse

from roomsense.agents.runtime.credentials import any_view, make_credentials

from .command import Command, tell


def _configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "deployment",
        nargs="?",
        metavar="FOLDER",
        help="the deployment folder or its deployment.toml (default: $ROOMSENSE_DEPLOYMENT, else the nearest)",
    )
    parser.add_argument(
        "--renew",
        action="store_true",
        help="make everything again: a new CA, new certificates and new passwords (restart every router and agent)",
    )


def _run(args: argparse.Namespace) -> int:
    written = make_credentials(any_view(args.deployment), renew=args.renew)
    for line in written.lines():
        tell(line)
    return 0


COMMANDS = [
    Command(
        path=("credentials",),
        help="make the CA, the servers' certificates and every identity's password of a secure deployment",
        configure=_configure,
        run=_run,
        examples=(
            "roomsense credentials deployments/building-secure",
            "roomsense credentials deployments/building-secure --renew",
        ),
    )
]
