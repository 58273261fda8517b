"""``roomsense query context|history|object …``: ask the room's queryables and print their JSON.

The selector is ``<prefix>/<area>/<path>`` and every ``NAME=VALUE`` becomes a
selector parameter, passed through as given (see docs/queries.md for what the
context and history agents accept, docs/protocol.md for the object state).
"""

from __future__ import annotations

import argparse
import json
import sys

import zenoh

from roomsense.agents.runtime import UsageError, open_session
from roomsense.protocol.keys import Keys

from .command import Command, add_deployment_flag, add_zenoh_flags, deployment_of, tell, zenoh_overrides


def build_selector(prefix: str, area: str, path: str, params: list[str]) -> str:
    """``<prefix>/<area>/<path>?a=1;b=2`` from the CLI's words."""
    for param in params:
        if "=" not in param and not param.startswith("_"):
            raise UsageError(f"parameter {param!r} must be NAME=VALUE")
    key = "/".join(part for part in (prefix, area, path.strip("/")) if part)
    return f"{key}?{';'.join(params)}" if params else key


def _configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("area", choices=("context", "history", "object"), help="which queryable to ask")
    parser.add_argument(
        "path", nargs="?", default="", help="key path under the area (object: the object's id; default: **)"
    )
    parser.add_argument("params", nargs="*", metavar="NAME=VALUE", help="selector parameters, e.g. since=10")
    add_deployment_flag(parser)
    parser.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for replies (default 5)")
    parser.add_argument("--compact", action="store_true", help="one JSON document per line")
    add_zenoh_flags(parser, wait_s=5.0)


def _run(args: argparse.Namespace) -> int:
    deployment = deployment_of(args)
    prefix = deployment.keys.prefix
    if args.area == "object":
        if not args.path:
            raise UsageError("query object needs the object's id")
        selector = build_selector(prefix, "objects", f"{args.path}/state", args.params)
    else:
        selector = build_selector(prefix, args.area, args.path or "**", args.params)
    indent = None if args.compact else 2
    replies = errors = 0
    with open_session(deployment, announce=tell, **zenoh_overrides(args)) as session:
        for reply in session.get(selector, timeout=args.timeout, consolidation=zenoh.ConsolidationMode.NONE):
            replies += 1
            if reply.ok is not None:
                payload = reply.ok.payload.to_bytes()
                try:
                    body = json.loads(payload)
                except ValueError:
                    body = payload.decode("utf-8", "replace")
                print(json.dumps({"key": str(reply.ok.key_expr), "value": body}, indent=indent, ensure_ascii=False))
            else:
                errors += 1
                text = reply.err.payload.to_bytes().decode("utf-8", "replace")
                print(f"roomsense query: error reply: {text}", file=sys.stderr)
        if replies == 0:
            tell(_nobody_answered(session, deployment.keys, args.area, selector, args.timeout))
            return 1
    return 1 if errors == replies else 0


ANSWERING_AGENT = {"context": "context", "history": "history", "object": "object"}


def _nobody_answered(session: zenoh.Session, keys: Keys, area: str, selector: str, timeout: float) -> str:
    """Why ``selector`` got no reply, as far as the room's liveliness tokens tell."""
    live = sorted(
        str(reply.ok.key_expr).rpartition("/agents/")[2]
        for reply in session.liveliness().get(keys.agent("*", "*"), timeout=min(timeout, 2.0))
        if reply.ok is not None
    )
    kind = ANSWERING_AGENT[area]
    answering = [token for token in live if token.startswith(f"{kind}/")]
    if answering:
        why = f"the {kind} agent ({', '.join(answering)}) is live but did not answer; is the key right?"
    elif live:
        why = f"no {kind} agent is live in {keys.prefix} (live: {', '.join(live)})"
    else:
        why = f"no agent at all is live in {keys.prefix}: is the room running (`roomsense up`)?"
    return f"no reply to {selector} within {timeout:g} s: {why}"


def _take_params(args: argparse.Namespace, extras: list[str]) -> None:
    """``NAME=VALUE`` words that came after an option (``query -d X history … _time=…``) are parameters too."""
    for word in extras:
        if word.startswith("-"):
            raise UsageError(f"unrecognized option {word!r} (see `roomsense query --help`)")
        if not args.path and not args.params and "=" not in word:
            args.path = word  # the key path came after an option too
        else:
            args.params.append(word)


COMMANDS = [
    Command(
        path=("query",),
        help="ask the context, history or object-state queryables",
        configure=_configure,
        run=_run,
        extras=_take_params,
        examples=(
            "roomsense query context objects",
            "roomsense query context nearest x=150 y=90 k=2",
            "roomsense query history objects/stand/trajectory '_time=[now(-5m)..]'",
            "roomsense query object stand since=0",
            "roomsense query -d deployments/e-playground context tiles --compact",
        ),
    )
]
