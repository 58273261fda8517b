"""``roomsense agent history``: the movement-history store (SQLite or PostgreSQL, ``history/**``)."""

from __future__ import annotations

import argparse
import logging
import threading
import time

from roomsense.agents.history.agent import HistoryAgent
from roomsense.agents.history.backend import open_backend
from roomsense.agents.runtime.deployment import load_deployment
from roomsense.agents.session import open_session, overrides_from_args, stop_on_signals

from .command import Command, add_deployment_flag, add_zenoh_flags

log = logging.getLogger(__name__)


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.add_argument("--id", default="main", help="the store's id in its liveliness token (default main)")
    parser.add_argument(
        "--db",
        metavar="URL",
        help="sqlite:///relative/path, sqlite:////absolute/path or postgresql://… (default: the deployment's)",
    )
    parser.add_argument(
        "--synchronous",
        choices=("NORMAL", "FULL"),
        default="NORMAL",
        help="SQLite durability: NORMAL survives kill -9, FULL also power loss (default NORMAL)",
    )
    parser.add_argument("--no-backfill", action="store_true", help="do not ask object agents for missed messages")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    add_zenoh_flags(parser)


def _run(args: argparse.Namespace) -> int:
    deployment = load_deployment(args.deployment)
    backend = open_backend(args.db or deployment.history.db, synchronous=args.synchronous)
    stop = threading.Event()
    try:
        with stop_on_signals(stop), open_session(deployment, **overrides_from_args(args)) as session:
            agent = HistoryAgent(deployment, session, backend, agent_id=args.id, backfill=not args.no_backfill)
            try:
                if not args.no_backfill:
                    live = agent.backfill_live_objects()
                    log.info("history store %s up on %s; backfilling %d live objects", args.id, backend.url, len(live))
                deadline = None if args.duration is None else time.monotonic() + args.duration
                while not stop.wait(0.2):
                    if deadline is not None and time.monotonic() >= deadline:
                        break
            finally:
                agent.close()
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
