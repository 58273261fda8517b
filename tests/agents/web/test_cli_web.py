"""How ``roomsense up`` starts the page beside a room: ``--web/--no-web``, ``--web-port`` and the child's command."""

from __future__ import annotations

import argparse

from roomsense.agents.cli.web import add_web_flags, web_child, web_missing
from roomsense.protocol.deployment import parse_deployment

from ...support.rooms import zoned_room

DEPLOYMENT = parse_deployment(zoned_room("web").format(endpoint="tcp/127.0.0.1:7447"))
WHERE = ["--deployment", "deployments/x", "--connect", "tcp/127.0.0.1:7447"]


def flags(*words: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_web_flags(parser)
    return parser.parse_args(list(words))


def test_on_by_default_on_the_deployments_port() -> None:
    command, url = web_child(flags(), DEPLOYMENT, WHERE) or ([], "")
    assert command == ["-v", "web", *WHERE, "--host", "127.0.0.1", "--port", "8080"]
    assert url == "http://127.0.0.1:8080/"
    assert web_missing() is None  # the test extra has aiohttp


def test_no_web_leaves_it_out_and_port_zero_is_a_free_port() -> None:
    assert web_child(flags("--no-web"), DEPLOYMENT, WHERE) is None
    command, url = web_child(flags("--web-port", "0"), DEPLOYMENT, WHERE, verbose=2) or ([], "")
    port = int(command[command.index("--port") + 1])
    assert port > 0 and url == f"http://127.0.0.1:{port}/" and command[:2] == ["-v", "-v"]
    command, url = web_child(flags("--web-port", "8099"), DEPLOYMENT, WHERE) or ([], "")
    assert command[-1] == "8099" and url.endswith(":8099/")
