"""``roomsense sim carpet``: both estimators side by side, JSON with the sweep's figures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from roomsense.agents.cli import main

ROOT = Path(__file__).resolve().parents[3]
DEPLOYMENT = str(ROOT / "deployments" / "smart-room")
FIELDS = {
    "position_mean_cm",
    "position_sd_cm",
    "position_p95_cm",
    "heading_mean_deg",
    "heading_sd_deg",
    "heading_p95_deg",
    "fix_rate",
    "no_fix",
    "by_readers",
}


def test_json_report_has_both_estimators(capsys: pytest.CaptureFixture[str]) -> None:
    status = main(["sim", "carpet", "--deployment", DEPLOYMENT, "--poses", "2000", "--repeats", "10", "--json"])
    report = json.loads(capsys.readouterr().out)
    assert status == 0
    assert set(report) == {"paper", "rigid"}
    for name in ("paper", "rigid"):
        assert set(report[name]) >= FIELDS
        assert report[name]["scans"] == 2000
        assert report[name]["test1"]["scans"] == 10 * 10 and report[name]["test2"]["scans"] == 16 * 10
    assert report["rigid"]["position_mean_cm"] < report["paper"]["position_mean_cm"]


def test_same_seed_same_report(capsys: pytest.CaptureFixture[str]) -> None:
    argv = [
        "sim",
        "carpet",
        "-d",
        DEPLOYMENT,
        "--poses",
        "500",
        "--repeats",
        "5",
        "--seed",
        "7",
        "--wrong",
        "0.02",
        "--json",
    ]
    main(argv)
    first = capsys.readouterr().out
    main(argv)
    assert capsys.readouterr().out == first


def test_text_report_prints_each_experiment(capsys: pytest.CaptureFixture[str]) -> None:
    status = main(["sim", "carpet", "-d", DEPLOYMENT, "--poses", "500", "--repeats", "5"])
    out = capsys.readouterr().out
    assert status == 0
    for words in ("random sweep: 500 poses", "test 1", "test 2", "by readers that read", "better on position"):
        assert words in out


@pytest.mark.parametrize("argv", [["--miss", "1.5"], ["--poses", "0"], ["--radius", "-1"]])
def test_bad_flags_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    with pytest.raises(SystemExit) as info:
        status = main(["sim", "carpet", "-d", DEPLOYMENT, *argv])
        raise SystemExit(status)
    assert info.value.code == 2
    assert "error" in capsys.readouterr().err
