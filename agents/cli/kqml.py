"""``roomsense kqml``: talk KQML to a facilitator, or run one over an in-memory fact store.

roomsense kqml '(ask-one :content (pose stand ?x ?y ?h))'     one message, print the replies
roomsense kqml                                               interactive: type messages, see replies
roomsense kqml --serve --fact '(pose stand 42.75 35.6 90.0)'  a facilitator answering from memory

A lost connection is opened again (``--reconnect`` seconds at most, said on stderr) and every
subscription sent again, so a ``subscribe`` prints on across a restart of the context agent. It
exits 1 when an answer is ``error`` or ``sorry``, when a question gets no answer in time, or when
the facilitator is not back in time; 130 on Ctrl-C.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys

from roomsense.agents.runtime.deployment import DeploymentNotFound
from roomsense.agents.runtime.errors import UsageError
from roomsense.agents.runtime.kqml import kqml_client_options, kqml_secret
from roomsense.kqml.client import KqmlClient, Subscription
from roomsense.kqml.errors import KqmlError, KqmlSyntaxError, TransportError
from roomsense.kqml.memory import MemoryProvider
from roomsense.kqml.message import Performative
from roomsense.kqml.server import KqmlServer
from roomsense.kqml.syntax import Parser, loads

from .command import Command, add_deployment_flag, deployment_of

DEFAULT_ADDRESS = ("127.0.0.1", 6200)
"""Where a facilitator is looked for when no deployment is found and neither --host nor --port is given."""

_ENDS = {"stream-all": "eos"}
_REFUSALS = ("error", "sorry")
"""Answers that refuse: the command exits 1 after it printed them."""
_UNANSWERED = ("tell", "untell", "insert", "uninsert", "register", "unregister")
"""Performatives a facilitator may accept without an answer: silence is not a failure for them."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("message", nargs="?", help="one KQML message to send (none: interactive prompt)")
    parser.add_argument("--host", default=None, help="facilitator host (default: the deployment's [kqml] host)")
    parser.add_argument("--port", "-p", type=int, default=None, help="facilitator port (default: the deployment's)")
    add_deployment_flag(parser)
    parser.add_argument("--name", "-n", default=None, help="register under this agent name")
    parser.add_argument("--timeout", "-t", type=float, default=5.0, help="seconds to wait for replies")
    parser.add_argument(
        "--reconnect",
        type=float,
        default=60.0,
        metavar="S",
        help="when the connection is lost, reconnect and resubscribe for up to S seconds (default 60; 0: exit)",
    )
    parser.add_argument("--secret-env", default="ROOMSENSE_KQML_SECRET", help="env variable holding the secret")
    parser.add_argument("--serve", action="store_true", help="run a facilitator over an in-memory fact store")
    parser.add_argument("--fact", action="append", default=[], metavar="FACT", help="with --serve: an initial fact")


def _secret(args: argparse.Namespace) -> str | None:
    return os.environ.get(args.secret_env) or getattr(args, "deployment_secret", None) or None


def _find_the_facilitator(args: argparse.Namespace) -> None:
    """Fill ``--host``/``--port`` (and the shared secret) from the deployment's ``[kqml]``, wherever it is found.

    Without ``-d`` and with no deployment to be found, it is 127.0.0.1:6200, the smart room's.
    """
    explicit = args.deployment is not None or args.room is not None
    try:
        deployment = deployment_of(args)
    except DeploymentNotFound:
        if explicit:
            raise
        deployment = None
    if deployment is None:
        host, port = DEFAULT_ADDRESS
    else:
        host, port = deployment.kqml.host, deployment.kqml.port
        args.deployment_secret = kqml_secret(deployment)
        args.kqml_options = dict(kqml_client_options(deployment))  # in the secure profile: TLS, user, password
    args.host = host if args.host is None else args.host
    args.port = port if args.port is None else args.port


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


async def _one(client: KqmlClient, text: str, timeout: float) -> int:
    message = Performative.from_expr(loads(text))
    if message.get("reply-with") is None:
        message.set("reply-with", f"cli-{os.getpid()}")
    if message.name == "subscribe":
        return await _follow(await client.standing(message))
    reply_with = str(message.get("reply-with"))
    queue = client.expect(reply_with)
    end = _ENDS.get(message.name, "")
    answered = False
    try:
        await client.send(message)
        while True:
            try:
                async with asyncio.timeout(timeout):
                    reply = await queue.get()
            except TimeoutError:
                if answered or message.name in _UNANSWERED:
                    return 0
                print(f"roomsense kqml: no answer within {timeout:g} s", file=sys.stderr, flush=True)
                return 1
            if not isinstance(reply, Performative):
                return _lost(client)
            answered = True
            print(reply.to_string(), flush=True)
            if reply.name in _REFUSALS:
                return 1
            if end == "" or reply.name == end:
                return 0
    finally:
        client.forget(reply_with)


async def _follow(subscription: Subscription) -> int:
    """Print every answer of a subscription, across reconnections, until it is refused or the facilitator is gone."""
    try:
        while (reply := await subscription.message()) is not None:
            print(reply.to_string(), flush=True)
            if reply.name == "error":  # a subscription's "sorry" is its answer now: it goes on
                return 1
    except TransportError as exc:
        print(f"roomsense kqml: {exc}", file=sys.stderr, flush=True)
        return 1
    return 0


def _lost(client: KqmlClient) -> int:
    print(f"roomsense kqml: the connection to {client.address} was lost before the answer", file=sys.stderr)
    return 1


async def _interactive(client: KqmlClient, timeout: float) -> int:
    loop = asyncio.get_running_loop()
    last_output = loop.time()
    followers: list[asyncio.Task[int]] = []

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
                return 0
            if not parser.pending:
                parser = Parser()  # a message's byte positions count from its own first byte
            for item in parser.feed(line.encode()):
                if isinstance(item, KqmlSyntaxError):
                    print(f"syntax error: {item}", file=sys.stderr)
                    continue
                try:
                    message = Performative.from_expr(item)
                except KqmlError as exc:
                    print(f"error: {exc}", file=sys.stderr)
                    continue
                if message.name == "subscribe":  # followed by a task of its own, sent again after a reconnection
                    followers.append(loop.create_task(_follow(await client.standing(message))))
                else:
                    await client.send(message)
    finally:
        printer.cancel()
        for follower in followers:
            follower.cancel()


def _status(text: str) -> None:
    print(f"roomsense kqml: {text}", file=sys.stderr, flush=True)


async def _client(args: argparse.Namespace) -> int:
    if args.reconnect < 0:
        raise UsageError(f"--reconnect must be >= 0 seconds, got {args.reconnect:g}")
    options = getattr(args, "kqml_options", {})
    async with KqmlClient(
        args.host,
        args.port,
        name=args.name or options.get("user"),
        secret=_secret(args) or options.get("secret"),
        user=options.get("user"),
        ssl=options.get("ssl"),
        timeout=args.timeout,
        reconnect=args.reconnect > 0,
        reconnect_timeout=args.reconnect,
        on_status=_status,
    ) as client:
        if args.message is None:
            return await _interactive(client, args.timeout)
        return await _one(client, args.message, args.timeout)


def run(args: argparse.Namespace) -> int:
    if args.host is None or args.port is None:
        _find_the_facilitator(args)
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
