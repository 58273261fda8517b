"""``roomsense agent floor``: scan a floor's tiles and publish its occupancy and player events."""

from __future__ import annotations

import argparse
import threading

from roomsense.agents.errors import UsageError
from roomsense.agents.floor.agent import FloorAgent, find_floor
from roomsense.agents.floor.registry import StudentRegistry, db_path
from roomsense.agents.runtime.deployment import load_deployment
from roomsense.agents.session import AgentRuntime, overrides_from_args

from .command import Command, add_deployment_flag, add_spec_overrides, add_zenoh_flags, parse_spec_overrides


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.add_argument("--floor", "-f", help="floor id (default: the deployment's first floor)")
    add_spec_overrides(
        parser,
        "--master",
        metavar="ID=SPEC",
        help="use SPEC (serial device, pyserial URL or sim-master://) for master ID instead of the deployment's",
    )
    parser.add_argument("--students-db", help="student registry file (default: the floor's students_db)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    add_zenoh_flags(parser)


def _run(args: argparse.Namespace) -> int:
    deployment = load_deployment(args.deployment)
    floor = find_floor(deployment, args.floor)
    specs = parse_spec_overrides(args.master, "--master", metavar="ID=SPEC")
    unknown = set(specs) - {m.id for m in floor.masters}
    if unknown:
        raise UsageError(f"--master names no master of floor {floor.id!r}: {', '.join(sorted(unknown))}")
    path = args.students_db or db_path(floor.students_db)
    with (
        StudentRegistry(path) as registry,
        AgentRuntime(deployment, "floor", floor.id, **overrides_from_args(args)) as runtime,
        FloorAgent(deployment, floor, runtime.session, registry, specs=specs),
    ):
        tiles = ", ".join(f"{m.id}: {len(m.tiles)} tiles" for m in floor.masters)
        print(f"roomsense floor agent {floor.id} on {runtime.keys.floor(floor.id)} ({tiles}; Ctrl-C stops)", flush=True)
        timer = threading.Timer(args.duration or 0.0, runtime.stop.set)
        timer.daemon = True
        if args.duration is not None:
            timer.start()
        try:
            runtime.wait()
        finally:
            timer.cancel()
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
