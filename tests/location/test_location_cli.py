"""The ``roomsense sim interference`` and ``roomsense agent location`` commands, in-process."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import zenoh

from roomsense.agents.cli import main

DEPLOYMENT = Path(__file__).resolve().parents[2] / "deployments" / "tag-grid"


def test_sim_interference_writes_the_figure_csv_and_a_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status = main(["sim", "interference", "--figure", "3a", "--runs", "30", "--seed", "4", "--out", str(tmp_path)])
    assert status == 0
    out, err = capsys.readouterr()
    rows = list(csv.reader((tmp_path / "fig3a.csv").open()))
    assert rows[0] == ["delta", "SA", "WA", "ML"]
    assert len(rows) == 6
    assert "Fig. 3a" in out and "localized" in out
    assert "fig.  3a [" in err and err.rstrip().endswith("5/5")  # one chunk per point


def test_sim_interference_sigma_reading_has_its_own_file(tmp_path: Path) -> None:
    args = ["sim", "interference", "-f", "6a", "-n", "10", "--fading", "sigma", "--nls", "-q", "--no-plot"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    rows = list(csv.reader((tmp_path / "fig6a-sigma.csv").open()))
    assert rows[0] == ["sigma2", "SA", "WA", "ML", "NLS"]


def test_unknown_terminal_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["agent", "location", "-d", str(DEPLOYMENT), "--terminal", "nobody"]) == 2
    assert "no terminal 'nobody' in the deployment (known: phone-1, phone-2, tablet)" in capsys.readouterr().err


def test_all_terminals_in_one_process(zenoh_endpoint: str, capsys: pytest.CaptureFixture[str]) -> None:
    conf = zenoh.Config()
    for key, value in (("mode", '"client"'), ("connect/endpoints", f'["{zenoh_endpoint}"]')):
        conf.insert_json5(key, value)
    conf.insert_json5("scouting/multicast/enabled", "false")
    poses: list[str] = []
    tokens: list[str] = []
    with zenoh.open(conf) as app:
        subscriber = app.declare_subscriber("lab/tag-grid/objects/*/pose", lambda s: poses.append(str(s.key_expr)))
        liveliness = app.liveliness().declare_subscriber(
            "lab/tag-grid/agents/terminal/*", lambda s: tokens.append(str(s.key_expr))
        )
        try:
            args = ["agent", "location", "-d", str(DEPLOYMENT), "-e", zenoh_endpoint, "-t", "all", "--duration", "1.2"]
            assert main(args) == 0
        finally:
            subscriber.undeclare()
            liveliness.undeclare()
    out = capsys.readouterr().out
    for terminal in ("phone-1", "phone-2", "tablet"):
        assert f"terminal {terminal}: " in out
        assert f"lab/tag-grid/agents/terminal/{terminal}" in tokens
    assert "lab/tag-grid/objects/tablet/pose" in poses  # the user-based one locates itself
