"""``roomsense kqml``: talk KQML to a facilitator, or run one over an in-memory fact store.

roomsense kqml '(ask-one :content (pose stand ?x ?y ?h))'     one message, print the replies
roomsense kqml                                               interactive: type messages, see replies
roomsense kqml --serve --fact '(pose stand 42.75 35.6 90.0)'  a facilitator answering from memory
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys

from roomsense.agents.runtime.errors import UsageError
from roomsense.kqml.client import KqmlClient
from roomsense.kqml.errors import KqmlError, KqmlSyntaxError
from roomsense.kqml.memory import MemoryProvider
from roomsense.kqml.message import Performative
from roomsense.kqml.server import KqmlServer
from roomsense.kqml.syntax import Parser, loads

from .command import Command

_ENDS = {"subscribe": None, "stream-all": "eos"}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("message", nargs="?", help="one KQML message to send (none: interactive prompt)")
    parser.add_argument("--host", default="127.0.0.1", help="facilitator host (default 127.0.0.1)")
    parser.add_argument("--port", "-p", type=int, default=6200, help="facilitator port (default 6200)")
    parser.add_argument("--name", "-n", default=None, help="register under this agent name")
    parser.add_argument("--timeout", "-t", type=float, default=5.0, help="seconds to wait for replies")
    parser.add_argument("--secret-env", default="ROOMSENSE_KQML_SECRET", help="env variable holding the secret")
    parser.add_argument("--serve", action="store_true", help="run a facilitator over an in-memory fact store")
    parser.add_argument("--fact", action="append", default=[], metavar="FACT", help="with --serve: an initial fact")


def _secret(args: argparse.Namespace) -> str | None:
    return os.environ.get(args.secret_env) or None


async def _serve(args: argparse.Namespace) -> int:
    try:
        facts = [tuple(loads(text)) for text in args.fact]
    except KqmlSyntaxError as exc:
        raise UsageError(f"--fact: {exc}") from exc
    provider = MemoryProvider(facts, functional={"pose": 1, "location": 1})
    async with KqmlServer(provider, host=args.host, port=args.port, secret=_secret(args)) as server:
        print(f"KQML facilitator on {args.host}:{server.port}", flush=True)
        await server.serve_forever()
    return 0


async def _one(client: KqmlClient, text: str, timeout: float) -> None:
    message = Performative.from_expr(loads(text))
    if message.get("reply-with") is None:
        message.set("reply-with", f"cli-{os.getpid()}")
    reply_with = str(message.get("reply-with"))
    queue = client.expect(reply_with)
    end = _ENDS.get(message.name, "")
    try:
        await client.send(message)
        while True:
            try:
                async with asyncio.timeout(None if end is None else timeout):
                    reply = await queue.get()
            except TimeoutError:
                return
            if not isinstance(reply, Performative):
                return
            print(reply.to_string(), flush=True)
            if end is None:
                continue
            if end == "" or reply.name in (end, "error", "sorry"):
                return
    finally:
        client.forget(reply_with)


async def _interactive(client: KqmlClient, timeout: float) -> None:
    loop = asyncio.get_running_loop()
    last_output = loop.time()

    async def show_incoming() -> None:
        nonlocal last_output
        while True:
            message = await client.incoming.get()
            print(message.to_string(), flush=True)
            last_output = loop.time()

    printer = asyncio.get_running_loop().create_task(show_incoming())
    parser = Parser()
    try:
        while True:
            if sys.stdin.isatty():
                print("kqml> " if not parser.pending else "...   ", end="", flush=True)
            line = await loop.run_in_executor(None, sys.stdin.readline)
            if not line:
                ended = loop.time()
                while loop.time() - max(last_output, ended) < min(0.5, timeout) and loop.time() - ended < timeout:
                    await asyncio.sleep(0.05)
                return
            for item in parser.feed(line.encode()):
                if isinstance(item, KqmlSyntaxError):
                    print(f"syntax error: {item}", file=sys.stderr)
                    continue
                try:
                    message = Performative.from_expr(item)
                except KqmlError as exc:
                    print(f"error: {exc}", file=sys.stderr)
                    continue
                await client.send(message)
    finally:
        printer.cancel()


async def _client(args: argparse.Namespace) -> int:
    async with KqmlClient(args.host, args.port, name=args.name, secret=_secret(args), timeout=args.timeout) as client:
        if args.message is None:
            await _interactive(client, args.timeout)
        else:
            await _one(client, args.message, args.timeout)
    return 0


def run(args: argparse.Namespace) -> int:
    try:
        return asyncio.run(_serve(args) if args.serve else _client(args))
    except KqmlSyntaxError as exc:
        raise UsageError(f"not a KQML message: {exc}") from exc
    except KqmlError as exc:
        print(f"roomsense kqml: {exc}", file=sys.stderr)
        return 1


COMMANDS = [
    Command(
        path=("kqml",),
        help="send KQML to a facilitator (one message or an interactive prompt), or --serve one",
        configure=configure,
        run=run,
    )
]
