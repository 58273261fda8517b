"""``roomsense agent context``: the context-management agent (state, derived events, ``context/**``, KQML)."""

from __future__ import annotations

import argparse
import logging
import threading
import time

from roomsense.agents.context.agent import ContextAgent
from roomsense.agents.errors import UsageError
from roomsense.agents.runtime.deployment import load_deployment
from roomsense.agents.session import open_session, overrides_from_args, stop_on_signals
from roomsense.protocol.deployment import Deployment

from .command import Command, add_deployment_flag, add_zenoh_flags

log = logging.getLogger(__name__)


def _configure(parser: argparse.ArgumentParser) -> None:
    add_deployment_flag(parser)
    parser.add_argument("--id", default="main", help="the agent's id in its liveliness token (default main)")
    kqml = parser.add_mutually_exclusive_group()
    kqml.add_argument("--kqml", metavar="HOST:PORT", help="serve KQML here (default: the deployment's [kqml])")
    kqml.add_argument("--no-kqml", action="store_true", help="do not serve KQML")
    parser.add_argument("--facing-tick", type=float, default=0.05, metavar="S", help="facing evaluation period")
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    add_zenoh_flags(parser)


def parse_host_port(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise UsageError(f"--kqml {text!r} must be HOST:PORT")
    return host, int(port)


def _kqml_secret(deployment: Deployment) -> str | None:
    settings = deployment.kqml
    if settings.secret:
        return settings.secret
    if settings.secret_file:
        path = deployment.resolve(settings.secret_file)
        try:
            return path.read_text().strip()
        except OSError as exc:
            raise UsageError(f"cannot read the KQML secret file {path}: {exc.strerror}") from None
    return None


def _run(args: argparse.Namespace) -> int:
    deployment = load_deployment(args.deployment)
    serve_kqml = not args.no_kqml and (args.kqml is not None or deployment.kqml.enabled)
    host, port = parse_host_port(args.kqml) if args.kqml else (deployment.kqml.host, deployment.kqml.port)
    stop = threading.Event()
    with stop_on_signals(stop), open_session(deployment, **overrides_from_args(args)) as session:
        agent = ContextAgent(deployment, session, agent_id=args.id, facing_tick_s=args.facing_tick)
        service = None
        provider = None
        try:
            started = time.monotonic()
            restored = agent.rebuild()
            log.info(
                "context agent %s up: %d objects restored in %.3f s", args.id, restored, time.monotonic() - started
            )
            if serve_kqml:
                from roomsense.agents.context.kqml_provider import ZenohContextProvider
                from roomsense.agents.context.kqml_service import KqmlService

                provider = ZenohContextProvider(agent)
                config = {"secret": _kqml_secret(deployment), "idle_timeout": deployment.kqml.idle_timeout_s}
                service = KqmlService(provider, host=host, port=port, **config).start()
                log.info("KQML served on %s:%d", host, service.port)
            deadline = None if args.duration is None else time.monotonic() + args.duration
            while not stop.wait(0.2):
                if deadline is not None and time.monotonic() >= deadline:
                    break
        finally:
            if service is not None:
                service.close()
            if provider is not None:
                provider.close()
            agent.close()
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
