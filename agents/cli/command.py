"""What a CLI module declares: a command path, its options and what it runs."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from roomsense.agents.runtime.deployment import load_deployment
from roomsense.agents.runtime.errors import UsageError
from roomsense.protocol.deployment import Deployment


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
    examples: tuple[str, ...] = ()
    """Command lines shown under the help's options (``roomsense …`` each)."""
    extras: Callable[[argparse.Namespace, list[str]], None] | None = None
    """Takes the words argparse did not place (e.g. ``NAME=VALUE`` after an option); without it they are an error."""


def add_deployment_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--deployment",
        "-d",
        metavar="FOLDER",
        help=(
            "deployment folder or its deployment.toml (default: $ROOMSENSE_DEPLOYMENT, else the nearest "
            "deployment.toml in this folder or above, else ./deployments/smart-room)"
        ),
    )
    parser.add_argument(
        "--room",
        metavar="ROOM",
        help="in a building's deployment, the room meant ('building' for the building as a whole)",
    )


def deployment_of(args: argparse.Namespace, *, object_id: str | None = None) -> Deployment:
    """The deployment :func:`add_deployment_flag` names: in a building, the room of ``--room`` or of the object."""
    return load_deployment(getattr(args, "deployment", None), room=getattr(args, "room", None), object_id=object_id)


def tell(text: str) -> None:
    """A line for the person at the terminal, on stderr (stdout stays for the command's output)."""
    print(f"roomsense: {text}", file=sys.stderr, flush=True)


AGENT_WAIT_S = 60.0
"""How long an agent waits for its router by default before it gives up (``--wait``)."""


def add_zenoh_flags(parser: argparse.ArgumentParser, *, wait_s: float = AGENT_WAIT_S) -> None:
    """The flags every zenoh-python example shares, overriding the deployment's ``[zenoh]``, and ``--wait``."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--wait",
        type=float,
        default=wait_s,
        metavar="S",
        help=f"wait up to S seconds for a router to answer (0: not at all; default {wait_s:g})",
    )
    group.add_argument("--mode", choices=("client", "peer", "router"), help="zenoh session mode")
    group.add_argument("--connect", "-e", action="append", metavar="ENDPOINT", help="endpoint to connect to")
    group.add_argument("--listen", "-l", action="append", metavar="ENDPOINT", help="endpoint to listen on")
    group.add_argument("--config", "-c", metavar="FILE", help="a zenoh JSON5 config file")


def zenoh_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The session overrides named by :func:`add_zenoh_flags` (``open_session``/``run_agents`` keywords)."""
    overrides: dict[str, Any] = {}
    for name, key in (("mode", "mode"), ("connect", "connect"), ("listen", "listen"), ("config", "config_file")):
        value = getattr(args, name, None)
        if value:
            overrides[key] = value
    wait = getattr(args, "wait", None)
    if wait is not None:
        overrides["wait_s"] = max(0.0, wait)
    return overrides


def add_duration_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: run until Ctrl-C)")


def add_spec_overrides(parser: argparse.ArgumentParser, flag: str, *, metavar: str, help: str) -> None:
    """A repeatable ``FLAG NAME=SPEC`` option: a device spec that replaces the deployment's for NAME."""
    parser.add_argument(flag, action="append", default=[], metavar=metavar, help=help)


def parse_spec_overrides(values: list[str], flag: str, *, metavar: str) -> dict[str, str]:
    """The values of an :func:`add_spec_overrides` option as ``{name: spec}``; a malformed one is a UsageError."""
    specs: dict[str, str] = {}
    for value in values:
        name, sep, spec = value.partition("=")
        if not sep or not name or not spec:
            raise UsageError(f"{flag} {value!r} is not {metavar}")
        specs[name] = spec
    return specs
