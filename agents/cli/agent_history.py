"""``roomsense agent history``: the movement-history store (SQLite or PostgreSQL, ``history/**``)."""

from __future__ import annotations

import argparse

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backends import open_backend
from roomsense.agents.history.scope import history_scope
from roomsense.agents.runtime import run_agents

from .command import Command, add_deployment_flag, add_duration_flag, add_zenoh_flags, zenoh_overrides


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.epilog = (
        "In a building: --room building runs the building's one store (every room without a [rooms.history] of its"
        " own, answering <site>/building/history/** and each of those rooms' history/**); --room ROOM runs the"
        " store of a room that has a [rooms.history] of its own."
    )
    parser.add_argument("--id", default="main", help="the store's id in its liveliness token (default main)")
    parser.add_argument(
        "--db",
        metavar="URL",
        help="sqlite:///relative/path (relative to the current directory), sqlite:////absolute/path or"
        " postgresql://… (default: the deployment's [history] db, relative to the deployment's folder)",
    )
    parser.add_argument(
        "--synchronous",
        choices=("NORMAL", "FULL"),
        default="NORMAL",
        help="SQLite durability: NORMAL survives kill -9, FULL also power loss (default NORMAL)",
    )
    parser.add_argument("--no-backfill", action="store_true", help="do not ask object agents for missed messages")
    add_duration_flag(parser)
    add_zenoh_flags(parser)


def _run(args: argparse.Namespace) -> int:
    scope = history_scope(args.deployment, args.room)
    deployment = scope.view
    url = args.db or deployment.resolve_url(deployment.history.db)
    backend = open_backend(url, synchronous=args.synchronous)
    try:
        agent = HistoryAgent(deployment, backend, agent_id=args.id, backfill=not args.no_backfill, scope=scope)
        run_agents(agent, overrides=zenoh_overrides(args), duration_s=args.duration)
    finally:
        backend.close()
    return 0


COMMANDS = [
    Command(
        path=("agent", "history"),
        help="run the history store: every pose and event, durable, queryable by time range",
        configure=_configure,
        run=_run,
        group_help="run one of the room's agents",
    )
]
