"""What a CLI module declares: a command path, its options and what it runs."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Command:
    """One ``roomsense`` subcommand.

    ``path`` places it in the tree (``("sim", "carpet")`` is ``roomsense sim carpet``);
    ``configure`` adds its arguments; ``run`` does the work and returns the exit status.
    """

    path: tuple[str, ...]
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    group_help: str = ""


def add_deployment_flag(parser: argparse.ArgumentParser, *, required: bool = False) -> None:
    parser.add_argument(
        "--deployment",
        "-d",
        default=None if required else "deployments/smart-room",
        required=required,
        help="deployment folder or its deployment.toml (default: deployments/smart-room)",
    )


def add_zenoh_flags(parser: argparse.ArgumentParser) -> None:
    """The flags every zenoh-python example shares, overriding the deployment's ``[zenoh]``."""
    group = parser.add_argument_group("zenoh")
    group.add_argument("--mode", choices=("client", "peer", "router"), help="zenoh session mode")
    group.add_argument("--connect", "-e", action="append", metavar="ENDPOINT", help="endpoint to connect to")
    group.add_argument("--listen", "-l", action="append", metavar="ENDPOINT", help="endpoint to listen on")
    group.add_argument("--config", "-c", metavar="FILE", help="a zenoh JSON5 config file")
