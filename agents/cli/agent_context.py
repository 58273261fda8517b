"""``roomsense agent context``: the context-management agent (state, derived events, ``context/**``, KQML)."""

from __future__ import annotations

import argparse

from roomsense.agents.context.agent import ContextAgent
from roomsense.agents.runtime import parse_host_port, run_agents
from roomsense.protocol.deployment import Deployment

from .command import Command, add_deployment_flag, add_duration_flag, add_zenoh_flags, deployment_of, zenoh_overrides


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.add_argument("--id", default="main", help="the agent's id in its liveliness token (default main)")
    kqml = parser.add_mutually_exclusive_group()
    kqml.add_argument("--kqml", metavar="HOST:PORT", help="serve KQML here (default: the deployment's [kqml])")
    kqml.add_argument("--no-kqml", action="store_true", help="do not serve KQML")
    parser.add_argument("--facing-tick", type=float, default=0.05, metavar="S", help="facing evaluation period")
    add_duration_flag(parser)
    add_zenoh_flags(parser)


def kqml_address(args: argparse.Namespace, deployment: Deployment) -> tuple[str, int] | None:
    """Where to serve KQML: ``--kqml``, else the deployment's ``[kqml]`` when enabled; ``None`` with ``--no-kqml``."""
    if args.no_kqml:
        return None
    if args.kqml is not None:
        return parse_host_port(args.kqml, what="--kqml")
    settings = deployment.kqml
    return (settings.host, settings.port) if settings.enabled else None


def _run(args: argparse.Namespace) -> int:
    deployment = deployment_of(args)
    agent = ContextAgent(
        deployment, agent_id=args.id, facing_tick_s=args.facing_tick, kqml_address=kqml_address(args, deployment)
    )
    run_agents(agent, overrides=zenoh_overrides(args), duration_s=args.duration)
    return 0


COMMANDS = [
    Command(
        path=("agent", "context"),
        help="run the context-management agent: room state, zone/proximity/facing events, context queries, KQML",
        configure=_configure,
        run=_run,
        group_help="run one of the room's agents",
    )
]
