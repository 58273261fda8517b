"""``roomsense agent object``: one mobile object's agent."""

from __future__ import annotations

import argparse

from roomsense.agents.object.build import build_object_agent
from roomsense.agents.runtime import run_agents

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
    parser.add_argument("--id", required=True, help="the object's id in the deployment")
    add_spec_overrides(
        parser,
        "--reader",
        metavar="NAME=SPEC",
        help="reader spec overriding the deployment's (e.g. R1=rdm6300:///dev/ttyUSB0, R2=sim://); repeatable",
    )
    parser.add_argument("--estimator", choices=("rigid", "paper"), help="pose estimator (default: the deployment's)")
    parser.add_argument("--kqml-report", metavar="HOST:PORT", default="", help="also tell every event to a KQML agent")
    parser.add_argument("--keepalive", type=float, default=1.0, metavar="S", help="pose keep-alive period (default 1)")
    parser.add_argument("--format", choices=("json", "msgpack"), default="json", help="payload format (default json)")
    add_duration_flag(parser)
    add_zenoh_flags(parser)


def _run(args: argparse.Namespace) -> int:
    agent = build_object_agent(
        deployment_of(args, object_id=args.id),
        args.id,
        readers=parse_spec_overrides(args.reader, "--reader", metavar="NAME=SPEC"),
        estimator=args.estimator or "",
        kqml_report=args.kqml_report,
        keepalive_s=args.keepalive,
        fmt=args.format,
    )
    run_agents(agent, overrides=zenoh_overrides(args), duration_s=args.duration)
    return 0


COMMANDS = [
    Command(
        path=("agent", "object"),
        help="run a mobile object's agent: read its readers, publish its pose and context events",
        configure=_configure,
        run=_run,
        group_help="run one of the room's agents",
    )
]
