"""``roomsense pose``: reads on the command line in, a pose (text or JSON) out, bad tuples → exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from roomsense.agents.cli import main

ROOT = Path(__file__).resolve().parents[3]
DEPLOYMENT = str(ROOT / "deployments" / "smart-room")
WORKED = ["R1=2,1,2,11", "R2=2,1,2,3", "R3=1,1,2,2", "R4=1,2,2,1"]


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    status = main(["pose", "--deployment", DEPLOYMENT, *argv])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_paper_worked_example_as_json(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(capsys, "--estimator", "paper", "--json", *WORKED)
    assert status == 0
    pose = json.loads(out)
    assert (pose["x"], pose["y"], pose["heading"]) == (42.75, 35.625, 90.0)
    assert pose["readers"] == ["R1", "R2", "R3", "R4"]
    assert pose["estimator"] == "paper" and pose["object"] == "stand"
    assert pose["sigma_xy"] > 0 and "untagged-cell" in pose["quality"]


def test_rigid_text_output_names_position_heading_and_readers(capsys: pytest.CaptureFixture[str]) -> None:
    # The stand at (150, 90) heading 0: each reader's nearest tag.
    status, out, _ = run(capsys, "--object", "stand", "R1=3,2,6,2", "R2=3,2,2,2", "R3=3,2,2,10", "R4=3,2,6,10")
    assert status == 0
    assert out.splitlines()[0] == "stand (rigid): x=149.750 cm  y=90.250 cm  heading=0.00°"
    assert "readers: R1, R2, R3, R4" in out
    assert "quality" not in out


def test_single_reader_has_no_heading(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(capsys, "--json", "R3=1,1,2,2")
    pose = json.loads(out)
    assert status == 0
    assert (pose["x"], pose["y"], pose["heading"]) == (12.75, 8.25, None)
    assert pose["quality"] == ["single-reader"]


def test_reads_that_disagree_are_no_fix_with_status_1(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(capsys, "--json", "R1=1,1,1,1", "R2=5,3,7,11")
    assert status == 1
    answer = json.loads(out)
    assert answer["fix"] is False and "disagree" in answer["reason"]


@pytest.mark.parametrize(
    ("reads", "words"),
    [
        (["R1=6,1,2,11"], ["R1", "m=6", "1..5"]),
        (["R1=1,1,1,12"], ["R1", "y=12", "1..11"]),
        (["R1=2,1,2"], ["R1=2,1,2", "four integers"]),
        (["R1=a,b,c,d"], ["four integers"]),
        (["R1"], ["READER=m,n,x,y"]),
        (["=1,1,1,1"], ["READER=m,n,x,y"]),
        (["R9=1,1,1,1"], ["R9", "no such reader"]),
        (["R1=1,1,1,1", "R1=1,1,3,1"], ["R1", "twice"]),
        (["R1=uid:FEEDFACE"], ["FEEDFACE", "tag map"]),
    ],
)
def test_bad_tuples_exit_2_with_a_clear_error(capsys: pytest.CaptureFixture[str], reads, words) -> None:
    status, out, err = run(capsys, *reads)
    assert status == 2
    assert out == ""
    assert err.startswith("roomsense: error: ")
    for word in words:
        assert word in err


def test_unknown_object_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    status, _, err = run(capsys, "--object", "piano", *WORKED)
    assert status == 2 and "piano" in err
