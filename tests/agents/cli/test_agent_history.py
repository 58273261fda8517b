"""``roomsense agent history``: where its database is, run in this process against a real router."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from roomsense.agents.cli.agent_history import COMMANDS

from ...support.rooms import write_deployment, zoned_room


def run_history_command(*argv: str) -> int:
    (command,) = COMMANDS
    parser = argparse.ArgumentParser()
    command.configure(parser)
    return command.run(parser.parse_args(argv))


def test_the_deployments_database_lives_in_its_folder_and_db_is_taken_as_written(
    tmp_path: Path, zenoh_endpoint: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = write_deployment(tmp_path / "deployment", zoned_room("hist").format(endpoint=zenoh_endpoint))
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert run_history_command("-d", str(folder), "--duration", "0.3", "--no-backfill") == 0
    assert (folder / "var" / "history.sqlite3").is_file()  # [history] db's default, sqlite:///var/…
    assert not (elsewhere / "var").exists()
    assert f"storing into sqlite:///{folder}/var/history.sqlite3\n" in capsys.readouterr().out
    given = ["--db", "sqlite:///given/h.sqlite3"]
    assert run_history_command("-d", str(folder), *given, "--duration", "0.3", "--no-backfill") == 0
    assert (elsewhere / "given" / "h.sqlite3").is_file()
    assert not (folder / "given").exists()
    assert "storing into sqlite:///given/h.sqlite3\n" in capsys.readouterr().out
