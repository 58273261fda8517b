"""``roomsense record --out FILE``: every sample of a room, and its liveliness tokens, to a recording."""

from __future__ import annotations

import argparse
from pathlib import Path

from roomsense.agents.recording.recorder import Recorder
from roomsense.agents.runtime import run_agents

from .command import Command, add_deployment_flag, add_duration_flag, add_zenoh_flags, deployment_of, zenoh_overrides


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.add_argument(
        "--out", "-o", required=True, type=Path, metavar="FILE", help="the recording to write (JSON lines)"
    )
    parser.add_argument("--keys", metavar="EXPR", help="key expression to record (default: <prefix>/**)")
    parser.add_argument("--overwrite", action="store_true", help="replace FILE if it exists")
    parser.add_argument("--id", default="main", help="the recorder's id in its liveliness token (default main)")
    add_duration_flag(parser)
    add_zenoh_flags(parser)


def _run(args: argparse.Namespace) -> int:
    recorder = Recorder(deployment_of(args), args.out, keys=args.keys, overwrite=args.overwrite, agent_id=args.id)
    run_agents(recorder, overrides=zenoh_overrides(args), duration_s=args.duration)
    return 0


COMMANDS = [
    Command(
        path=("record",),
        help="record every sample of the room (and its liveliness tokens) to a file, for roomsense replay",
        configure=_configure,
        run=_run,
        examples=(
            "roomsense record --out var/afternoon.jsonl",
            "roomsense record --out stand.jsonl --duration 60 --keys 'lab/smart-room/objects/stand/**'",
        ),
    )
]
