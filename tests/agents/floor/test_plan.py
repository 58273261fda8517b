"""`roomsense floor plan` and the E-Playground deployment."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from roomsense.agents.cli import main
from roomsense.agents.runtime import load_deployment
from roomsense.agents.runtime.devices import parse_spec

ROOT = Path(__file__).resolve().parents[3]


def test_plan_json_for_the_papers_floor(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["floor", "plan", "--tiles", "12", "--baud", "38400", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["t_scan_one_tile_ms"] == pytest.approx(4.7208, abs=1e-4)
    assert result["t_scan_ms"] == pytest.approx(56.65, abs=1e-3)
    assert result["t_scan_mod_ms"] == pytest.approx(92.014, abs=1e-3)
    assert result["masters"] == 1


def test_plan_for_48_tiles_and_a_given_pc_overhead(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["floor", "plan", "-n", "48", "--baud", "38400", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["masters"] == 4
    assert main(["floor", "plan", "-n", "48", "--baud", "115200", "--spi", "2e6", "--air", "1e6", "--w", "14"]) == 0
    text = capsys.readouterr().out
    assert "T_scan-mod        (eq. 10)" in text and "masters needed" in text
    assert main(["floor", "plan", "-n", "10", "--baud", "38400", "--t-pc", "0", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["t_scan_mod_ms"] == pytest.approx(47.208, abs=1e-3)


def test_plan_that_cannot_work_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["floor", "plan", "-n", "4", "--baud", "1200"]) == 2
    assert "no number of masters can keep up" in capsys.readouterr().err


def test_the_e_playground_deployment() -> None:
    deployment = load_deployment(ROOT / "deployments" / "e-playground")
    playground, hall = deployment.floors
    assert (playground.tiles, playground.columns, playground.w, playground.baud) == (12, 4, 13, 38400)
    assert (playground.tile_width, playground.tile_height) == (50.0, 50.0)
    assert playground.spi_bps == playground.air_bps == 2e6
    assert playground.model().t_scan_mod(12) < playground.t_reader_ms
    assert hall.tiles == 48 and len(hall.masters) == 4
    for master in hall.masters:
        assert hall.model(master.baud).t_scan_mod(len(master.tiles)) < hall.t_reader_ms
    assert sorted(t for m in hall.masters for t in m.tiles) == list(range(1, 49))
    assert {s.id for s in playground.students} >= {"amira", "omar"}
    assert playground.tile_centre(6) == (75.0, 75.0)
    for master in (*playground.masters, *hall.masters):
        assert parse_spec(master.spec, "master").driver == "sim"
