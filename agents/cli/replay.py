"""``roomsense replay FILE``: a recording back on the bus, with its original spacing, under its prefix or another."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from roomsense.agents.recording.replayer import Replayer
from roomsense.agents.runtime import UsageError, run_agents
from roomsense.protocol.errors import KeyExprError
from roomsense.protocol.keys import Keys

from .command import Command, add_deployment_flag, add_duration_flag, add_zenoh_flags, deployment_of, zenoh_overrides


def speed(text: str) -> float:
    """``--speed``: a factor above 0, or ``max`` (as fast as the bus takes the samples)."""
    if text.strip().lower() in ("max", "inf", "full"):
        return math.inf
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (or 'max')") from None
    if not value > 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} must be above 0 (or 'max')")
    return value


def _configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, metavar="FILE", help="a recording written by roomsense record")
    add_deployment_flag(parser)
    parser.add_argument(
        "--speed", type=speed, default=1.0, metavar="X", help="X times as fast as recorded (default 1; max: no waits)"
    )
    parser.add_argument(
        "--prefix", metavar="SITE/ROOM", help="replay under this key prefix instead of the recording's own"
    )
    parser.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C or --duration")
    parser.add_argument(
        "--context",
        action="store_true",
        help="replay the recorded context events too (left out by default: a context agent derives them again)",
    )
    parser.add_argument("--id", default="main", help="the replayer's id in its liveliness token (default main)")
    add_duration_flag(parser)
    add_zenoh_flags(parser)


def _run(args: argparse.Namespace) -> int:
    if args.prefix is not None:
        try:
            keys = Keys(args.prefix)
        except KeyExprError as exc:
            raise UsageError(f"--prefix {args.prefix!r}: {exc} (for example --prefix lab/replay)") from None
        if keys.site_wide_scope:
            raise UsageError(f"--prefix {args.prefix!r} names every room of a site: give one room, e.g. lab/replay")
    replayer = Replayer(
        deployment_of(args),
        args.file,
        speed=args.speed,
        prefix=args.prefix,
        loop=args.loop,
        context=args.context,
        agent_id=args.id,
    )
    run_agents(replayer, overrides=zenoh_overrides(args), duration_s=args.duration)
    return 0


COMMANDS = [
    Command(
        path=("replay",),
        help="put a recording back on the bus with its original spacing, as if the room were live",
        configure=_configure,
        run=_run,
        examples=(
            "roomsense replay deployments/smart-room/recordings/test1.jsonl --prefix lab/replay",
            "roomsense replay var/afternoon.jsonl --speed 10 --loop --prefix lab/replay",
            "roomsense replay var/afternoon.jsonl --speed max --prefix lab/bench",
        ),
    )
]
