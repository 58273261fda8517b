"""``roomsense agent object``: the thin CLI builds the object's agent and runs it for ``--duration``."""

from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

from roomsense.agents.cli import main

from ...support.rooms import cart_room, write_deployment

STILL = '{ route = "static", waypoints = [[120.0, 90.0, 0.0]], miss = 0.0, neighbour = 0.0 }'


def test_runs_for_its_duration_and_says_which_readers_it_reads(
    tmp_path: Path, zenoh_endpoint: str, zenoh_client: zenoh.Session, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = write_deployment(tmp_path / "room", cart_room(STILL, scan_hz=20.0))
    poses: list[str] = []
    subscriber = zenoh_client.declare_subscriber("lab/test/objects/cart/pose", lambda s: poses.append(str(s.key_expr)))
    argv = ["agent", "object", "-d", str(folder), "--id", "cart", "--connect", zenoh_endpoint, "--duration", "1.5"]
    status = main(argv)
    subscriber.undeclare()
    out = capsys.readouterr().out
    assert status == 0
    readers = ", ".join(f"R{i} (sim://)" for i in range(1, 5))
    where, said = out.splitlines()
    assert where.startswith(f"roomsense deployment {folder} (lab/test); zenoh ") and f"via {zenoh_endpoint}" in where
    assert said == f"roomsense object agent cart on lab/test, readers {readers}"
    assert poses, "the agent published its pose while it ran"


@pytest.mark.parametrize(
    ("flag", "message"),
    [
        ("R1", "--reader 'R1' is not NAME=SPEC"),
        ("R1=/dev/ttyUSB0", "reader spec '/dev/ttyUSB0' is not '<driver>:<serial-url>'"),
        ("R7=sim://", "object 'stand' has no reader R7"),
    ],
)
def test_a_bad_reader_flag_exits_2_saying_why(flag: str, message: str, capsys: pytest.CaptureFixture[str]) -> None:
    status = main(["agent", "object", "--id", "stand", "--reader", flag])
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith("roomsense: error: ") and message in err
