"""``roomsense agent object``: one mobile object's agent."""

from __future__ import annotations

import argparse
import threading

from roomsense.agents.object.runner import ObjectAgentOptions, run_object_agent
from roomsense.agents.runtime.deployment import load_deployment
from roomsense.agents.session import overrides_from_args, stop_on_signals

from .command import Command, add_deployment_flag, add_spec_overrides, add_zenoh_flags, parse_spec_overrides


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.add_argument("--id", required=True, help="the object's id in the deployment")
    add_spec_overrides(
        parser,
        "--reader",
        metavar="NAME=SPEC",
        help="reader spec overriding the deployment's (e.g. R1=/dev/ttyUSB0, R2=sim://); repeatable",
    )
    parser.add_argument("--estimator", choices=("rigid", "paper"), help="pose estimator (default: the deployment's)")
    parser.add_argument("--kqml-report", metavar="HOST:PORT", default="", help="also tell every event to a KQML agent")
    parser.add_argument("--keepalive", type=float, default=1.0, metavar="S", help="pose keep-alive period (default 1)")
    parser.add_argument("--format", choices=("json", "msgpack"), default="json", help="payload format (default json)")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    add_zenoh_flags(parser)


def _run(args: argparse.Namespace) -> int:
    deployment = load_deployment(args.deployment)
    options = ObjectAgentOptions(
        object_id=args.id,
        readers=parse_spec_overrides(args.reader, "--reader", metavar="NAME=SPEC"),
        estimator=args.estimator or "",
        kqml_report=args.kqml_report,
        keepalive_s=args.keepalive,
        fmt=args.format,
        duration_s=args.duration,
        zenoh=overrides_from_args(args),
    )
    stop = threading.Event()
    with stop_on_signals(stop):
        run_object_agent(deployment, options, stop)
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
