"""``roomsense agent location``: the location server, or terminals (``--terminal ID`` or ``--terminal all``)."""

from __future__ import annotations

import argparse

import msgspec

from roomsense.agents.location.repository import find_terminal
from roomsense.agents.location.server import LocationServer
from roomsense.agents.location.terminal import SIMULATED, TerminalAgent
from roomsense.agents.runtime import UsageError, run_agents
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.location.algorithms import ALGORITHMS
from roomsense.protocol.location.config import TerminalConfig

from .command import Command, add_deployment_flag, add_duration_flag, add_zenoh_flags, deployment_of, zenoh_overrides


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.add_argument("--id", default="main", help="the location server's agent id (default: main)")
    parser.add_argument(
        "--algorithm", choices=ALGORITHMS, help="positioning algorithm for every terminal (default: each terminal's)"
    )
    parser.add_argument(
        "--terminal", "-t", metavar="ID", help="run this terminal (or 'all' of them) instead of the location server"
    )
    parser.add_argument(
        "--simulate", action="store_true", help=f"terminal: read with {SIMULATED} (walking the grid), whatever its spec"
    )
    parser.add_argument(
        "--positioning", choices=("server", "user"), help="terminal: server-based or user-based (default: its mode)"
    )
    add_duration_flag(parser)
    parser.add_argument("--seed", type=int, help="terminal: override its simulation seed")
    add_zenoh_flags(parser)


def _run_server(args: argparse.Namespace) -> int:
    deployment = deployment_of(args)
    server = LocationServer(deployment, agent_id=args.id, algorithm=args.algorithm)
    run_agents(server, overrides=zenoh_overrides(args), duration_s=args.duration)
    counters = server.counters
    print(
        f"location server {args.id}: {counters.estimates} estimates, {counters.rejected} rejected "
        f"({counters.taglists} tag lists, {counters.queries} queries)",
        flush=True,
    )
    return 0


def _terminals(deployment: Deployment, args: argparse.Namespace) -> list[TerminalConfig]:
    """The terminals asked for, with the command line's algorithm and seed."""
    if args.terminal == "all":
        terminals = list(deployment.terminals)
        if not terminals:
            raise UsageError("the deployment has no [[terminals]]")
    else:
        terminals = [find_terminal(deployment, args.terminal)]
    if args.algorithm:
        terminals = [msgspec.structs.replace(t, algorithm=args.algorithm) for t in terminals]
    if args.seed is not None:
        terminals = [msgspec.structs.replace(t, sim=msgspec.structs.replace(t.sim, seed=args.seed)) for t in terminals]
    return terminals


def _run_terminals(args: argparse.Namespace) -> int:
    deployment = deployment_of(args)
    spec = SIMULATED if args.simulate else None
    agents = [
        TerminalAgent(deployment, terminal, mode=args.positioning, spec=spec)
        for terminal in _terminals(deployment, args)
    ]
    run_agents(agents, overrides=zenoh_overrides(args), duration_s=args.duration)
    for agent in agents:
        print(f"terminal {agent.terminal.id}: {agent.seq} scans, {agent.estimates} estimates", flush=True)
    return 0


def _run(args: argparse.Namespace) -> int:
    return _run_terminals(args) if args.terminal else _run_server(args)


COMMANDS = [
    Command(
        path=("agent", "location"),
        help="run the location server (TagList -> LocationEstimate), or one terminal with --terminal",
        configure=_configure,
        run=_run,
        group_help="run an agent",
    )
]
