"""``roomsense reader``: list the drivers, scan a simulated reader run as a real process, and bad input → exit 2."""

from __future__ import annotations

import json
import selectors
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from roomsense.agents.cli import main
from roomsense.agents.readers.simdevice import Rdm6300Device, SimTag

EM_MAPPED = "1A62E3086C"
EM_UNMAPPED = "0F00A1B2C3"
ISO_TAG = "E007000012345678"


class Simulator:
    """``roomsense reader simulate`` in a child process, with its first JSON line (the spec) read."""

    def __init__(self, *argv: str) -> None:
        command = [sys.executable, "-m", "roomsense.agents", "reader", "simulate", *argv, "--json"]
        self.process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.banner = json.loads(self._first_line(timeout=20.0))

    def _first_line(self, timeout: float) -> str:
        assert self.process.stdout is not None
        with selectors.DefaultSelector() as selector:
            selector.register(self.process.stdout, selectors.EVENT_READ)
            if not selector.select(timeout):
                self.process.kill()
                pytest.fail(f"the simulator printed nothing within {timeout} s")
        line = self.process.stdout.readline()
        if not line:
            _, err = self.process.communicate(timeout=10)
            pytest.fail(f"the simulator exited with {self.process.returncode}: {err}")
        return line

    def stop(self) -> dict[str, int]:
        """SIGTERM, then the counters it printed on the way out."""
        self.process.send_signal(signal.SIGTERM)
        out, err = self.process.communicate(timeout=10)
        assert self.process.returncode == 0, err
        return json.loads(out.splitlines()[-1])["sent"]

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.communicate(timeout=10)


@pytest.fixture
def simulators() -> Iterator[list[Simulator]]:
    started: list[Simulator] = []
    yield started
    for simulator in started:
        simulator.kill()


def scan(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[list[dict[str, Any]], dict[str, int]]:
    """``reader scan --json`` in-process: the per-scan objects and the final stats."""
    status = main(["reader", "scan", *argv, "--json"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    lines = [json.loads(line) for line in captured.out.splitlines()]
    return lines[:-1], lines[-1]["stats"]


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    status = main(list(argv))
    captured = capsys.readouterr()
    return status, captured.out, captured.err


@pytest.fixture
def deployment(tmp_path: Path) -> Path:
    folder = tmp_path / "room"
    folder.mkdir()
    (folder / "deployment.toml").write_text(
        f'site = "lab"\nroom = "bench"\n\n[[tags]]\nuid = "{EM_MAPPED.lower()}"\ncell = [2, 1, 2, 11]\n'
    )
    return folder


def test_list_names_every_driver_with_its_spec_form(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(capsys, "reader", "list")
    assert status == 0
    assert "spec: rdm6300:///dev/ttyUSB0" in out and "spec: feig:///dev/ttyUSB1?address=255" in out
    status, out, _ = run(capsys, "reader", "list", "--json")
    drivers = {entry["driver"]: entry for entry in map(json.loads, out.splitlines())}
    assert {"rdm6300", "feig", "sim"} <= set(drivers)
    assert drivers["feig"]["spec"] == "feig:///dev/ttyUSB1?address=255"
    assert "hold_ms" in drivers["rdm6300"]["options"] and "ISO 15693" in drivers["feig"]["description"]


def test_unknown_driver_exits_2_naming_it(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, err = run(capsys, "reader", "scan", "acme:///dev/ttyUSB0", "--count", "1")
    assert status == 2 and out == ""
    assert err.startswith("roomsense: error: unknown reader driver 'acme' (known: feig, rdm6300, sim")


def test_port_that_cannot_be_opened_exits_2(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    missing = tmp_path / "ttyUSB9"
    status, _, err = run(capsys, "reader", "scan", f"rdm6300://{missing}", "--count", "1")
    assert status == 2
    assert f"roomsense: error: reader R1: cannot open '{missing}'" in err


@pytest.mark.parametrize(
    ("device", "tag", "message"),
    [
        ("rdm6300", "1A62E308", "rdm6300 UIDs are 10 hex digits, got 8"),
        ("feig", "E007000012345678=2,1", "expected UID or UID=m,n,x,y"),
        ("rdm6300", f"{EM_MAPPED}=2,1,2,11", "EM4100 tags hold no cell"),
    ],
)
def test_simulate_rejects_bad_tags(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, device: str, tag: str, message: str
) -> None:
    status, _, err = run(capsys, "reader", "simulate", device, "--link", str(tmp_path / "R1"), "--tag", tag)
    assert status == 2 and message in err
    assert not (tmp_path / "R1").exists()


def test_simulate_refuses_to_replace_a_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    (tmp_path / "ttyUSB0").write_text("not a pty")
    status, _, err = run(capsys, "reader", "simulate", "rdm6300", "--link", str(tmp_path / "ttyUSB0"))
    assert status == 2 and "exists and is not a symlink" in err
    assert (tmp_path / "ttyUSB0").read_text() == "not a pty"


def test_rdm6300_on_a_pty_shows_tags_in_turn_mapped_by_the_deployment(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, deployment: Path, simulators: list[Simulator]
) -> None:
    link = tmp_path / "R1"
    simulator = Simulator(
        "rdm6300", "--link", str(link), "--tag", EM_MAPPED, "--tag", EM_UNMAPPED,
        "--dwell", "0.25", "--frame-interval", "0.02", "--bad-rate", "0.5", "--seed", "7",
    )  # fmt: skip
    simulators.append(simulator)
    assert simulator.banner["spec"] == f"rdm6300://{link}" and link.is_symlink()
    assert simulator.banner["tags"] == [EM_MAPPED, EM_UNMAPPED]

    reads, stats = scan(capsys, simulator.banner["spec"], "-d", str(deployment), "--count", "20", "--interval", "0.05")
    sent = simulator.stop()

    assert len(reads) == 20 and stats["scans"] == 20
    cells = {read["uid"]: read["cell"] for read in reads if read["uid"] is not None}
    assert cells == {EM_MAPPED: {"m": 2, "n": 1, "x": 2, "y": 11, "carpet": ""}, EM_UNMAPPED: None}
    assert stats["bad_checksum"] + stats["truncated"] > 0
    # The driver sees a subset of what the device sent (frames sent before it opened the port are dropped).
    for counter in ("frames_ok", "bad_checksum", "truncated"):
        assert stats[counter] <= sent[counter], counter
    assert stats["frames_ok"] >= 20 - stats["no_tag"]
    assert not link.exists()


@pytest.mark.parametrize("where", ["pty", "tcp"])
def test_feig_counters_match_the_devices_exactly(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, simulators: list[Simulator], where: str
) -> None:
    place = ["--link", str(tmp_path / "R2")] if where == "pty" else ["--tcp", "0"]
    simulator = Simulator(
        "feig", *place, "--tag", f"{ISO_TAG}=2,1,2,11",
        "--bad-rate", "0.4", "--fault", "checksum", "--fault", "truncated", "--seed", "3",
    )  # fmt: skip
    simulators.append(simulator)
    spec = simulator.banner["spec"]
    assert spec == (f"feig://{tmp_path / 'R2'}?parity=N" if where == "pty" else f"feig:{simulator.banner['url']}")
    # A generous inter-byte gap: a loaded machine must not split a whole answer into a "truncated" one.
    spec += ("&" if "?" in spec else "?") + "gap_ms=200"

    reads, stats = scan(capsys, spec, "--count", "8", "--interval", "0", "--timeout", "3")
    sent = simulator.stop()

    assert len(reads) == 8
    assert {"m": 2, "n": 1, "x": 2, "y": 11, "carpet": ""} in [read["cell"] for read in reads]
    assert {read["uid"] for read in reads} <= {ISO_TAG, None}
    assert sent["bad_checksum"] + sent["truncated"] > 0
    for counter in ("frames_ok", "bad_checksum", "truncated"):
        assert stats[counter] == sent[counter], counter
    assert sent["requests"] == sent["frames_ok"] + sent["bad_checksum"] + sent["truncated"]
    assert stats["timeouts"] == 0


def test_simulate_stops_after_its_duration_and_prints_its_counters() -> None:
    command = [sys.executable, "-m", "roomsense.agents", "reader", "simulate", "rdm6300", "--tcp", "0"]
    done = subprocess.run(
        [*command, "--tag", EM_MAPPED, "--frame-interval", "0.02", "--duration", "0.5"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == 0, done.stderr
    first, second, last = done.stdout.splitlines()
    assert first.startswith("rdm6300 simulator at socket://127.0.0.1:") and f"(tag {EM_MAPPED})" in first
    assert second.startswith("scan it with: roomsense reader scan rdm6300:socket://127.0.0.1:")
    # Nobody connected: every frame was dropped, none reached a wire.
    assert last.startswith("sent: frames ok 0, bad checksums 0, truncated 0, garbage bytes 0, requests 0, dropped ")
    assert int(last.rsplit(" ", 1)[1]) > 0


def test_text_output_names_uid_cell_and_counters(
    capsys: pytest.CaptureFixture[str], rdm_pty: Rdm6300Device, deployment: Path
) -> None:
    rdm_pty.show(SimTag(EM_MAPPED))
    status, out, _ = run(capsys, "reader", "scan", f"rdm6300://{rdm_pty.url}", "-d", str(deployment), "-n", "2")
    rdm_pty.hide()
    assert rdm_pty.wait_until(lambda sent: True)  # what was sent is on the wire, so the next open drops it
    status_empty, out_empty, _ = run(
        capsys, "reader", "scan", f"rdm6300://{rdm_pty.url}", "-n", "1", "--timeout", "0.1"
    )
    assert status == status_empty == 0
    first, *reads, stats = out.splitlines()
    assert first == f"scanning rdm6300://{rdm_pty.url} as R1 (1 UID mapped); Ctrl-C stops"
    assert len(reads) == 2 and all(line.endswith(f"  {EM_MAPPED}  cell 2,1,2,11") for line in reads)
    assert stats.startswith("stats: scans 2, frames ok ") and ", no tag 0," in stats
    assert out_empty.splitlines()[1].endswith("  no tag") and ", no tag 1," in out_empty
