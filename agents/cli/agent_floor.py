"""``roomsense agent floor``: scan a floor's tiles and publish its occupancy and player events."""

from __future__ import annotations

import argparse

from roomsense.agents.floor.agent import FloorAgent, find_floor
from roomsense.agents.runtime import UsageError, run_agents

from .command import (
    Command,
    add_deployment_flag,
    add_duration_flag,
    add_spec_overrides,
    add_zenoh_flags,
    deployment_of,
    parse_spec_overrides,
    zenoh_overrides,
)


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.add_argument("--floor", "-f", help="floor id (default: the deployment's first floor)")
    add_spec_overrides(
        parser,
        "--master",
        metavar="ID=SPEC",
        help="use SPEC (master:///dev/ttyUSB0, master:socket://HOST:PORT?baud=38400, sim://) "
        "for master ID instead of the deployment's",
    )
    parser.add_argument(
        "--students-db", help="student registry file (default: the floor's students_db, in the deployment's folder)"
    )
    add_duration_flag(parser)
    add_zenoh_flags(parser)


def _run(args: argparse.Namespace) -> int:
    deployment = deployment_of(args)
    floor = find_floor(deployment, args.floor)
    specs = parse_spec_overrides(args.master, "--master", metavar="ID=SPEC")
    unknown = set(specs) - {m.id for m in floor.masters}
    if unknown:
        raise UsageError(f"--master names no master of floor {floor.id!r}: {', '.join(sorted(unknown))}")
    agent = FloorAgent(deployment, floor, specs=specs, students_db=args.students_db)
    run_agents(agent, overrides=zenoh_overrides(args), duration_s=args.duration)
    return 0


COMMANDS = [
    Command(
        path=("agent", "floor"),
        help="scan an interactive floor and publish occupancy and player events",
        configure=_configure,
        run=_run,
        group_help="run an agent",
    )
]
