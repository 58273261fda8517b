"""``roomsense record`` and ``roomsense replay`` as real processes against a real router, as an operator runs them."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

from roomsense.agents.cli import main
from roomsense.agents.recording.files import RecordingFile
from roomsense.agents.runtime import load_deployment, open_session, put_message, stamp
from roomsense.protocol import codec
from roomsense.protocol.messages import Pose
from roomsense.protocol.recording import Sample

from ...support.processes import kill_if_running, roomsense_command
from ...support.rooms import write_deployment, zoned_room
from ...support.waiting import wait_for

SHIPPED = Path(__file__).resolve().parents[3] / "deployments" / "smart-room" / "recordings"


@pytest.fixture
def folder(tmp_path: Path, zenoh_endpoint: str) -> Path:
    return write_deployment(tmp_path / "room", zoned_room("rec").format(endpoint=zenoh_endpoint))


def pose(session: zenoh.Session, seq: int, x: float) -> tuple[Pose, zenoh.Timestamp]:
    now, hlc, timestamp = stamp(session)
    message = Pose(
        object="cart", seq=seq, time=now, x=x, y=50.0, heading=0.0, sigma_xy=2.0, sigma_heading=1.0,
        readers=("R1",), estimator="rigid", hlc=hlc,
    )  # fmt: skip
    return message, timestamp


def start(log: Path, *args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(roomsense_command(*args), stdout=log.open("ab"), stderr=subprocess.STDOUT)


def token_seen(session: zenoh.Session, key: str) -> bool:
    return any(reply.ok is not None for reply in session.liveliness().get(key, timeout=1.0))


def test_record_says_what_and_where_then_how_many_and_replay_puts_them_back(folder: Path, tmp_path: Path) -> None:
    deployment = load_deployment(folder)
    out = tmp_path / "cart.jsonl"
    log = tmp_path / "record.log"
    with open_session(deployment) as session:
        token = session.liveliness().declare_token(deployment.keys.agent("object", "cart"))
        recorder = start(log, "record", "-d", str(folder), "--out", str(out), "--duration", "30")
        try:
            wait_for(lambda: token_seen(session, "lab/rec/agents/recorder/main"), what="the recorder", timeout=30)
            wait_for(lambda: out.is_file() and b'"record":"token"' in out.read_bytes(), what="the cart's token")
            for seq in range(10):
                message, timestamp = pose(session, seq + 1, 10.0 * seq)
                put_message(session, deployment.keys.object_pose("cart"), message, timestamp=timestamp)
                time.sleep(0.02)  # a recorded spacing the replay keeps
            wait_for(lambda: out.read_bytes().count(b'"record":"sample"') == 10, what="ten samples on disk")
            recorder.send_signal(signal.SIGINT)
            assert recorder.wait(20) == 0
        finally:
            kill_if_running(recorder)
            token.undeclare()
    text = log.read_text()
    assert f"recorder main: recording lab/rec/** and the tokens of lab/rec/agents/** to {out}" in text
    assert "recorder: 10 samples and 1 token change of lab/rec/** in " in text and f"written to {out}" in text
    recording = RecordingFile(out)
    assert len([r for r in recording.records() if isinstance(r, Sample)]) == 10 and recording.ended

    received: list[Pose] = []
    with open_session(deployment) as session:
        subscriber = session.declare_subscriber("lab/replayed/objects/cart/pose", lambda s: received.append(_pose(s)))
        replay = subprocess.run(
            roomsense_command("replay", str(out), "-d", str(folder), "--prefix", "lab/replayed"),
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        wait_for(lambda: len(received) == 10, what="ten replayed poses")
        subscriber.undeclare()
    assert replay.returncode == 0, replay.stderr
    assert f"replaying {out} (lab/rec/**, recorded " in replay.stdout and "into lab/replayed at 1x" in replay.stdout
    assert f"replayer: 10 samples of {out} replayed into lab/replayed in " in replay.stdout
    assert [p.x for p in received] == [10.0 * i for i in range(10)]
    assert [p.seq - received[0].seq for p in received] == list(range(10))


def _pose(sample: zenoh.Sample) -> Pose:
    return codec.decode(sample.payload.to_bytes(), Pose)


def test_a_recorder_killed_leaves_a_recording_readable_to_its_last_whole_record(folder: Path, tmp_path: Path) -> None:
    deployment = load_deployment(folder)
    out = tmp_path / "killed.jsonl"
    recorder = start(tmp_path / "record.log", "record", "-d", str(folder), "--out", str(out))
    try:
        with open_session(deployment) as session:
            token = session.liveliness().declare_token(deployment.keys.agent("object", "cart"))
            wait_for(lambda: out.is_file() and b'"record":"token"' in out.read_bytes(), what="the recorder", timeout=30)
            seq = 0
            while out.read_bytes().count(b'"record":"sample"') < 200:  # a steady stream, killed in the middle
                for _ in range(20):
                    seq += 1
                    message, timestamp = pose(session, seq, float(seq % 300))
                    put_message(session, deployment.keys.object_pose("cart"), message, timestamp=timestamp)
                time.sleep(0.005)
            os.kill(recorder.pid, signal.SIGKILL)
            recorder.wait(10)
            token.undeclare()
    finally:
        kill_if_running(recorder)
    recording = RecordingFile(out)
    samples = [r for r in recording.records() if isinstance(r, Sample)]
    assert len(samples) >= 200 and not recording.ended  # no end record: it was killed, and what is there reads
    seqs = [int(s.payload.split('"seq":', 1)[1].split(",", 1)[0]) for s in samples]
    assert seqs == list(range(1, len(seqs) + 1))  # every whole record, in order, none lost before the last


def test_replay_loops_until_its_duration(folder: Path) -> None:
    replay = subprocess.run(
        roomsense_command(
            "replay", str(SHIPPED / "test2.jsonl"), "-d", str(folder), "--prefix", "lab/looped",
            "--speed", "max", "--loop", "--duration", "3",
        ),
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert replay.returncode == 0, replay.stderr
    assert "into lab/looped at full speed, looping (Ctrl-C stops)" in replay.stdout
    summary = next(line for line in replay.stdout.splitlines() if "replayer: " in line and "samples of" in line)
    samples = int(summary.split("replayer: ", 1)[1].split()[0])
    passes = int(summary.split(" pass", 1)[0].rsplit("(", 1)[1])
    assert passes >= 2 and (passes - 1) * 249 < samples <= passes * 249  # the last pass cut by --duration


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (
            ["replay", "nowhere.jsonl"],
            "roomsense: error: no recording at nowhere.jsonl: give the file `roomsense record --out` wrote",
        ),
        (["replay", "{garbage}"], "roomsense: error: {garbage}: line 1: not a recording record"),
        (
            ["replay", "{shipped}", "--prefix", "lab"],
            "roomsense: error: --prefix 'lab': prefix 'lab' must be '<site>/<room>'",
        ),
        (["replay", "{shipped}", "--prefix", "lab/*"], "names every room of a site: give one room, e.g. lab/replay"),
        (["replay", "{shipped}", "--speed", "0"], "argument --speed: '0' must be above 0 (or 'max')"),
        (["record", "--out", "{shipped}"], "exists already: give another --out, or --overwrite to replace it"),
        (["record", "--out", "{tmp}/x.jsonl", "--keys", "lab/**/"], "--keys 'lab/**/' is not a key expression"),
    ],
)
def test_errors_name_what_was_wrong_and_the_remedy(
    folder: Path, tmp_path: Path, args: list[str], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    garbage = tmp_path / "garbage.jsonl"
    garbage.write_text("hello\n")
    names = {"garbage": str(garbage), "shipped": str(SHIPPED / "test1.jsonl"), "tmp": str(tmp_path)}
    argv = [a.format(**names) for a in args]
    try:
        status = main([*argv, "-d", str(folder), "--wait", "5"])
    except SystemExit as stopped:  # argparse's own errors
        status = int(stopped.code or 0)
    assert status == 2
    stderr = capsys.readouterr().err
    assert says.format(**names) in stderr
    assert "Traceback" not in stderr
