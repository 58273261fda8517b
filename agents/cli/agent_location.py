"""``roomsense agent location``: the location server, or terminals (``--terminal ID`` or ``--terminal all``)."""

from __future__ import annotations

import argparse
import contextlib
import threading

import msgspec

from roomsense.agents.errors import UsageError
from roomsense.agents.location.repository import find_terminal, load_estimator
from roomsense.agents.location.server import LocationServer
from roomsense.agents.location.terminal import TerminalAgent
from roomsense.agents.runtime.deployment import load_deployment
from roomsense.agents.session import AgentRuntime, declare_token, open_session, overrides_from_args, run_until_signal
from roomsense.protocol.location.algorithms import ALGORITHMS

from .command import Command, add_deployment_flag, add_zenoh_flags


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
        "--simulate", action="store_true", help="terminal: simulate its reader walking the grid, whatever its spec"
    )
    parser.add_argument(
        "--positioning", choices=("server", "user"), help="terminal: server-based or user-based (default: its mode)"
    )
    parser.add_argument("--duration", type=float, metavar="S", help="terminal: stop after S seconds")
    parser.add_argument("--seed", type=int, help="terminal: override its simulation seed")
    add_zenoh_flags(parser)


def _run_server(args: argparse.Namespace) -> int:
    deployment = load_deployment(args.deployment)
    estimator = load_estimator(deployment)
    with (
        AgentRuntime(deployment, "location", args.id, **overrides_from_args(args)) as runtime,
        LocationServer(deployment, runtime.session, algorithm=args.algorithm, estimator=estimator) as server,
    ):
        print(
            f"roomsense location server {args.id}: {len(estimator.repository)} tags, queryable {server.query_key}, "
            f"tag lists on {runtime.keys.location('*', 'taglist')} (Ctrl-C stops)",
            flush=True,
        )
        runtime.wait()
        counters = server.counters
    print(
        f"location server {args.id}: {counters.estimates} estimates, {counters.rejected} rejected "
        f"({counters.taglists} tag lists, {counters.queries} queries)",
        flush=True,
    )
    return 0


def _run_terminal(args: argparse.Namespace) -> int:
    deployment = load_deployment(args.deployment)
    if args.terminal == "all":
        terminals = list(deployment.terminals)
        if not terminals:
            raise UsageError("the deployment has no [[terminals]]")
    else:
        terminals = [find_terminal(deployment, args.terminal)]
    if args.algorithm:
        terminals = [msgspec.structs.replace(t, algorithm=args.algorithm) for t in terminals]
    stop = threading.Event()
    with contextlib.ExitStack() as stack:
        session = stack.enter_context(open_session(deployment, **overrides_from_args(args)))
        agents = []
        for terminal in terminals:
            token = declare_token(session, deployment.keys.agent("terminal", terminal.id))
            stack.callback(token.undeclare)
            agent = TerminalAgent(
                deployment, terminal, session, mode=args.positioning, seed=args.seed, simulate=args.simulate
            )
            agents.append(stack.enter_context(agent))
            print(
                f"roomsense terminal {terminal.id} ({agent.mode}-based, {terminal.algorithm}) at "
                f"{terminal.sim.scan_hz:g} Hz on {deployment.keys.location(terminal.id, '*')} (Ctrl-C stops)",
                flush=True,
            )
        workers = [
            threading.Thread(target=agent.run, args=(stop,), kwargs={"duration_s": args.duration}, daemon=True)
            for agent in agents
        ]
        for worker in workers:
            worker.start()
        if args.duration is None:
            run_until_signal(stop)
        else:
            for worker in workers:
                worker.join()
        stop.set()
        for worker in workers:
            worker.join(5.0)
    for agent in agents:
        print(f"terminal {agent.terminal.id}: {agent.seq} scans, {agent.estimates} estimates", flush=True)
    return 0


def _run(args: argparse.Namespace) -> int:
    return _run_terminal(args) if args.terminal else _run_server(args)


COMMANDS = [
    Command(
        path=("agent", "location"),
        help="run the location server (TagList -> LocationEstimate), or one terminal with --terminal",
        configure=_configure,
        run=_run,
        group_help="run an agent",
    )
]
