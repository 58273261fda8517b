"""``roomsense agent building``: the building's context (every object's room, building queries, KQML)."""

from __future__ import annotations

import argparse

from roomsense.agents.building.agent import BuildingContextAgent
from roomsense.agents.runtime import parse_host_port, run_agents
from roomsense.agents.runtime.deployment import load_building
from roomsense.protocol.building import Building

from .command import Command, add_duration_flag, add_zenoh_flags, zenoh_overrides


def _configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--deployment",
        "-d",
        metavar="FOLDER",
        help=(
            "the building's deployment folder or its deployment.toml (default: $ROOMSENSE_DEPLOYMENT, else the "
            "nearest deployment.toml in this folder or above); a single room's deployment is a building of one room"
        ),
    )
    parser.add_argument("--id", default="main", help="the agent's id in its liveliness token (default main)")
    kqml = parser.add_mutually_exclusive_group()
    kqml.add_argument("--kqml", metavar="HOST:PORT", help="serve KQML here (default: the building's [kqml], port 6210)")
    kqml.add_argument("--no-kqml", action="store_true", help="do not serve KQML")
    add_duration_flag(parser)
    add_zenoh_flags(parser)


def kqml_address(args: argparse.Namespace, building: Building) -> tuple[str, int] | None:
    """``--kqml``, else the building's ``[kqml]`` when enabled; ``None`` with ``--no-kqml``."""
    if args.no_kqml:
        return None
    if args.kqml is not None:
        return parse_host_port(args.kqml, what="--kqml")
    settings = building.kqml
    return (settings.host, settings.port) if settings.enabled else None


def _run(args: argparse.Namespace) -> int:
    building = load_building(args.deployment)
    agent = BuildingContextAgent(building, agent_id=args.id, kqml_address=kqml_address(args, building))
    run_agents(agent, overrides=zenoh_overrides(args), duration_s=args.duration)
    return 0


COMMANDS = [
    Command(
        path=("agent", "building"),
        help="run the building's context: every object's room across the rooms, building queries, KQML (in-room …)",
        configure=_configure,
        run=_run,
        group_help="run one of the room's agents",
        examples=(
            "roomsense agent building -d deployments/building",
            "roomsense query --room building context rooms",
        ),
    )
]
