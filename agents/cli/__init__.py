"""The ``roomsense`` command line.

Every module of this package that defines ``COMMANDS`` (a list of
:class:`~.command.Command`) contributes subcommands; ``main`` builds the tree.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import pkgutil
import sys
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, version

from roomsense.agents.runtime.errors import AgentError
from roomsense.protocol.errors import ProtocolError

from .command import Command


def _discover() -> list[Command]:
    commands: list[Command] = []
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        if info.name == "command":
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        commands.extend(getattr(module, "COMMANDS", ()))
    return commands


def _version() -> str:
    try:
        return version("roomsense")
    except PackageNotFoundError:  # run from a tree that is not installed
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="roomsense",
        description="RFID smart-room context middleware",
        epilog="examples:\n  roomsense up\n  roomsense watch --no-poses\n  roomsense query context objects\n"
        "  roomsense agent object --id stand --reader R1=rdm6300:///dev/ttyUSB0\n"
        "  roomsense COMMAND --help",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"roomsense {_version()}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    groups: dict[tuple[str, ...], argparse._SubParsersAction] = {
        (): parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    }
    for command in sorted(_discover(), key=lambda c: c.path):
        for depth in range(1, len(command.path)):
            prefix = command.path[:depth]
            if prefix not in groups:
                group_parser = groups[prefix[:-1]].add_parser(prefix[-1], help=command.group_help or None)
                groups[prefix] = group_parser.add_subparsers(
                    dest="_".join(("command", *prefix)), metavar="COMMAND", required=True
                )
        epilog = "examples:\n" + "\n".join(f"  {line}" for line in command.examples) if command.examples else None
        sub = groups[command.path[:-1]].add_parser(
            command.path[-1],
            help=command.help,
            description=command.help,
            epilog=epilog,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        command.configure(sub)
        sub.set_defaults(_run=command.run, _extras=command.extras)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args, extras = parser.parse_known_args(argv)
    level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        if extras:
            if args._extras is None:
                parser.error(f"unrecognized arguments: {' '.join(extras)}")
            args._extras(args, extras)
        return int(args._run(args) or 0)
    except (ProtocolError, AgentError) as exc:
        print(f"roomsense: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader of our output went away (`roomsense watch | head`): stop quietly.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
