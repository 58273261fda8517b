"""The ``roomsense agent location`` command, in-process."""

from __future__ import annotations

import json
from pathlib import Path

import msgspec
import pytest
import zenoh

from roomsense.agents.cli import main
from roomsense.agents.location.devices import SimulatedTerminal
from roomsense.agents.location.repository import find_terminal, grid_of_terminal, load_estimator, load_repository
from roomsense.agents.runtime import load_deployment
from roomsense.protocol.messages import DetectedTag, TagList

from ...support.network import loopback_config


def test_unknown_terminal_is_a_usage_error(tag_grid_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["agent", "location", "-d", str(tag_grid_dir), "--terminal", "nobody"]) == 2
    assert "no terminal 'nobody' in the deployment (known: phone-1, phone-2, tablet)" in capsys.readouterr().err


def test_all_terminals_in_one_process(
    tag_grid_dir: Path, zenoh_endpoint: str, capsys: pytest.CaptureFixture[str]
) -> None:
    poses: list[str] = []
    tokens: list[str] = []
    with zenoh.open(loopback_config("client", connect=[zenoh_endpoint])) as app:
        subscriber = app.declare_subscriber("lab/tag-grid/objects/*/pose", lambda s: poses.append(str(s.key_expr)))
        liveliness = app.liveliness().declare_subscriber(
            "lab/tag-grid/agents/terminal/*", lambda s: tokens.append(str(s.key_expr))
        )
        try:
            args = ["agent", "location", "-d", str(tag_grid_dir), "-e", zenoh_endpoint, "-t", "all"]
            assert main([*args, "--duration", "1.2"]) == 0
        finally:
            subscriber.undeclare()
            liveliness.undeclare()
    out = capsys.readouterr().out
    for terminal in ("phone-1", "phone-2", "tablet"):
        assert f"terminal {terminal}: " in out
        assert f"lab/tag-grid/agents/terminal/{terminal}" in tokens
    assert "lab/tag-grid/objects/tablet/pose" in poses  # the user-based one locates itself


def test_a_hardware_terminal_simulated_with_a_seed_of_its_own(
    tag_grid_dir: Path, tmp_path: Path, zenoh_endpoint: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--simulate`` reads with ``sim://`` whatever the terminal's spec; ``--seed`` replaces its seed."""
    room = tmp_path / "room"
    room.mkdir()
    text = (tag_grid_dir / "deployment.toml").read_text()
    (room / "deployment.toml").write_text(
        text.replace('id = "phone-1"', 'id = "phone-1"\nspec = "rdm6300:///dev/null/x"')
    )
    poses: dict[int, tuple[float, float]] = {}

    def keep(sample: zenoh.Sample) -> None:
        pose = json.loads(sample.payload.to_bytes())
        poses[pose["seq"]] = (pose["x"], pose["y"])

    args = ["agent", "location", "-d", str(room), "-e", zenoh_endpoint, "-t", "phone-1", "--positioning", "user"]
    with zenoh.open(loopback_config("client", connect=[zenoh_endpoint])) as app:
        subscriber = app.declare_subscriber("lab/tag-grid/objects/phone-1/pose", keep)
        try:
            assert main([*args, "--simulate", "--seed", "9", "--duration", "1.2"]) == 0
        finally:
            subscriber.undeclare()
    out = capsys.readouterr().out
    described = "roomsense terminal phone-1 (user-based, wa) at 2 Hz on lab/tag-grid/location/phone-1/*, reading sim://"
    assert described in out

    deployment = load_deployment(room)
    terminal = find_terminal(deployment, "phone-1")
    seeded = msgspec.structs.replace(terminal, sim=msgspec.structs.replace(terminal.sim, seed=9))
    walker = SimulatedTerminal(seeded, grid_of_terminal(deployment, seeded), load_repository(deployment))
    estimator = load_estimator(deployment)
    expected = {}
    for seq in range(1, max(poses) + 1):
        tags = tuple(DetectedTag(tag, rss) for tag, rss in walker.scan_tags(0.4, 0.5).items())
        fix = estimator.estimate(TagList(terminal="phone-1", seq=seq, time=1.0, tags=tags), "wa")
        expected[seq] = (fix.x, fix.y)
    assert poses and all(poses[seq] == pytest.approx(expected[seq]) for seq in poses)
