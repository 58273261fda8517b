"""The recorder and the replayer over a real router: what a recording holds, and what a replay puts on the bus."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec
import pytest
import zenoh

from roomsense.agents.recording.errors import RecordingFileError, ReplayRefused
from roomsense.agents.recording.files import RecordingFile, RecordingWriter
from roomsense.agents.recording.recorder import Recorder
from roomsense.agents.recording.replayer import Replayer
from roomsense.agents.runtime import put_message, stamp
from roomsense.protocol import codec
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.messages import ObjectMoved, Pose, ZoneEntered
from roomsense.protocol.recording import FORMAT, VERSION, End, Header, Sample, Token, sample_record

from ...support.waiting import wait_for
from .conftest import Collected


def pose(seq: int, t: float, hlc: str, x: float = 100.0, object_id: str = "stand") -> Pose:
    return Pose(
        object=object_id,
        seq=seq,
        time=t,
        x=x,
        y=100.0,
        heading=90.0,
        sigma_xy=2.0,
        sigma_heading=1.0,
        readers=("R1", "R2"),
        estimator="rigid",
        hlc=hlc,
        room="smart-room",
    )


def test_the_recorder_writes_every_sample_and_the_objects_tokens(
    room: Callable[[str], Deployment], sessions: Callable[[], zenoh.Session], tmp_path: Path
) -> None:
    deployment = room("smart-room")
    keys = deployment.keys
    out = tmp_path / "rec.jsonl"
    publisher = sessions()
    recorder = Recorder(deployment, out).start(sessions())
    try:
        # the recorder's subscriber and token watch are routed once it sees a token that came after it
        token = publisher.liveliness().declare_token(keys.agent("object", "stand"))
        wait_for(lambda: recorder.tokens >= 1, what="the stand's token recorded")
        now, hlc, timestamp = stamp(publisher)
        first = pose(1, now, hlc)
        put_message(publisher, keys.object_pose("stand"), first, timestamp=timestamp)
        moved = ObjectMoved(object="stand", seq=2, time=now, pose=first, distance=6.5, turn=0.0, hlc=hlc)
        put_message(publisher, keys.object_events("stand"), moved)
        publisher.put(f"{keys.prefix}/raw/blob", b"\x00\xff binary", timestamp=publisher.new_timestamp())
        publisher.delete(f"{keys.prefix}/raw/blob", timestamp=publisher.new_timestamp())
        ahead = time.strftime("%Y-%m-%dT%H:%M:%S.000000000Z", time.gmtime(time.time() - 3600.0))
        skewed = zenoh.Timestamp.parse_rfc3339(f"{ahead}/{publisher.zid()}")  # a clock an hour behind
        publisher.put(f"{keys.prefix}/raw/skewed", b"late", timestamp=skewed)
        outside = "lab/elsewhere/objects/stand/pose"
        publisher.put(outside, codec.encode(first), timestamp=publisher.new_timestamp())
        wait_for(lambda: recorder.samples >= 5, what="five samples recorded")
        token.undeclare()
        wait_for(lambda: recorder.tokens >= 2, what="the token's end recorded")
    finally:
        recorder.close()
    recording = RecordingFile(out)
    header = recording.header
    assert (header.format, header.version, header.site, header.room) == (FORMAT, VERSION, "lab", "smart-room")
    assert header.prefix == keys.prefix and header.keys == f"{keys.prefix}/**" and header.recorder
    records = list(recording.records())
    assert recording.ended and not recording.cut
    samples = [r for r in records if isinstance(r, Sample)]
    tokens = [(r.key, r.kind) for r in records if isinstance(r, Token)]
    assert tokens == [(keys.agent("object", "stand"), "put"), (keys.agent("object", "stand"), "delete")]
    assert [s.key.rsplit("/", 2)[-2:] for s in samples] == [
        ["stand", "pose"],
        ["stand", "events"],
        ["raw", "blob"],
        ["raw", "blob"],
        ["raw", "skewed"],
    ]
    recorded_pose, recorded_event, blob, deleted, late = samples
    assert abs(late.time - time.time()) < 600.0 and late.hlc == str(skewed)  # recorded at its arrival, hlc kept
    assert recorded_pose.payload_bytes() == codec.encode(first)
    assert recorded_pose.hlc == hlc and recorded_pose.time == pytest.approx(now, abs=1e-6)
    assert recorded_pose.encoding == "application/json;roomsense/pose"
    assert recorded_event.encoding == "application/json;roomsense/object-moved"
    assert blob.base64 and blob.payload_bytes() == b"\x00\xff binary"
    assert deleted.kind == "delete"
    lines = out.read_bytes().splitlines()
    assert msgspec.json.decode(lines[-1]) == {
        "record": "end",
        "time": msgspec.json.decode(lines[-1])["time"],
        "samples": 5,
        "tokens": 2,
    }


def write_recording(path: Path, records: list[Any], *, start: float, prefix: str = "lab/smart-room") -> Path:
    site, room_name = prefix.split("/")
    header = Header(
        format=FORMAT, version=VERSION, site=site, room=room_name, prefix=prefix, keys=f"{prefix}/**", start=start
    )
    writer = RecordingWriter(path, header)
    writer.write(records)
    writer.close()
    return path


HLC_A = "{ntp}/aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa"
POSE = "application/json;roomsense/pose"


def hlc_at(t: float) -> str:
    return HLC_A.format(ntp=int(t * 2**32))


def an_old_recording(path: Path, *, start: float, context: bool = True) -> Path:
    """Ten minutes old: two poses, an event carrying the first, a context event, a binary blob and a delete."""
    p1, p2 = pose(5000, start + 0.1, hlc_at(start + 0.1)), pose(5002, start + 0.3, hlc_at(start + 0.3), x=110.0)
    moved = ObjectMoved(
        object="stand", seq=5001, time=start + 0.15, pose=p1, distance=6.5, turn=0.0, hlc=hlc_at(start + 0.15)
    )
    zone = ZoneEntered(object="stand", seq=900, time=start + 0.2, zone="stage", hlc=hlc_at(start + 0.2))
    records: list[Any] = [
        Token(time=start + 0.05, key="lab/smart-room/agents/object/stand", kind="put"),
        sample_record(
            p1.time,
            "lab/smart-room/objects/stand/pose",
            codec.encode(p1),
            encoding="application/json;roomsense/pose",
            hlc=p1.hlc,
        ),
        sample_record(
            moved.time,
            "lab/smart-room/objects/stand/events",
            codec.encode(moved),
            encoding="application/json;roomsense/object-moved",
            hlc=moved.hlc,
        ),
        sample_record(
            p2.time,
            "lab/smart-room/objects/stand/pose",
            codec.encode(p2),
            encoding="application/json;roomsense/pose",
            hlc=p2.hlc,
        ),
        sample_record(start + 0.35, "lab/smart-room/raw/blob", b"\x00\xff binary", encoding="application/octet-stream"),
        sample_record(start + 0.4, "lab/smart-room/raw/blob", b"", kind="delete"),
        Token(time=start + 0.5, key="lab/smart-room/agents/object/stand", kind="delete"),
        End(time=start + 0.6, samples=5, tokens=2),
    ]
    if context:
        records.insert(
            3,
            sample_record(
                zone.time,
                "lab/smart-room/context/events",
                codec.encode(zone),
                encoding="application/json;roomsense/zone-entered",
                hlc=zone.hlc,
            ),
        )
    return write_recording(path, records, start=start)


def test_a_replay_is_retimed_renumbered_and_spoken_for_by_the_replaying_session(
    room: Callable[[str], Deployment], sessions: Callable[[], zenoh.Session], tmp_path: Path
) -> None:
    target = room("replay")
    start = time.time() - 600.0
    recording = an_old_recording(tmp_path / "old.jsonl", start=start)
    listener = sessions()
    received: list[zenoh.Sample] = []
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            received.append(sample)

    subscriber = listener.declare_subscriber("lab/**", on_sample)
    tokens: list[tuple[str, bool]] = []
    watch = listener.liveliness().declare_subscriber(
        "lab/**", lambda s: tokens.append((str(s.key_expr), s.kind == zenoh.SampleKind.PUT))
    )
    replaying = sessions()
    replayer = Replayer(target, recording, prefix="lab/replay")
    begun = time.time()
    with replayer.start(replaying):
        wait_for(lambda: ("lab/replay/agents/replayer/main", True) in tokens, what="the route to the listener")
        replayer.run(threading.Event())
    wait_for(lambda: len(received) >= 4, what="four samples")
    wait_for(lambda: ("lab/replay/agents/object/stand", False) in tokens, what="the stand's token gone")
    subscriber.undeclare()
    watch.undeclare()
    keys = [(str(s.key_expr), s.kind == zenoh.SampleKind.PUT) for s in received]
    assert keys == [
        ("lab/replay/objects/stand/pose", True),
        ("lab/replay/objects/stand/events", True),
        ("lab/replay/objects/stand/pose", True),
        ("lab/replay/raw/blob", True),
        ("lab/replay/raw/blob", False),
    ]  # nothing on the recorded prefix, and the recorded context event left out (a context agent derives it)
    assert replayer.skipped == 1 and replayer.samples == 5
    assert [t for t in tokens if "/object/" in t[0]] == [
        ("lab/replay/agents/object/stand", True),
        ("lab/replay/agents/object/stand", False),
    ]
    first, moved, second = (codec.decode(s.payload.to_bytes(), _kind(s)) for s in received[:3])
    zid = str(replaying.zid())
    for message, sample in zip((first, moved, second), received, strict=False):
        assert message.hlc == str(sample.timestamp) and message.hlc.endswith(zid)
        stamped = sample.timestamp.get_time_as_ntp64().as_secs_f64()
        assert begun - 1.0 <= message.time <= time.time() + 1.0  # ten minutes later: now
        assert abs(message.time - stamped) < 0.01  # the recorded gap between time and timestamp (0) is kept
    assert first.room == "replay" and second.room == "replay" and moved.pose.room == "replay"
    shift = first.seq - 5000
    assert shift >= round((begun - start) * 1000) - 50
    assert (moved.seq, second.seq) == (5001 + shift, 5002 + shift)
    assert moved.pose.hlc == first.hlc and moved.pose.seq == first.seq  # the event's pose is the replayed pose
    assert second.time - first.time == pytest.approx(0.2, abs=0.05)  # the recorded spacing, at 1x
    assert received[3].payload.to_bytes() == b"\x00\xff binary"


def _kind(sample: zenoh.Sample) -> Any:
    return Pose if str(sample.key_expr).endswith("/pose") else ObjectMoved


def test_context_events_are_replayed_when_asked(
    room: Callable[[str], Deployment], sessions: Callable[[], zenoh.Session], tmp_path: Path
) -> None:
    target = room("replay")
    start = time.time() - 60.0
    recording = an_old_recording(tmp_path / "old.jsonl", start=start)
    listener = sessions()
    events = Collected(listener, "lab/replay/context/events")
    replayer = Replayer(target, recording, prefix="lab/replay", context=True, speed=4.0)
    with replayer.start(sessions()):
        wait_for(lambda: listener.liveliness().get("lab/replay/agents/replayer/main", timeout=1.0), what="a route")
        replayer.run(threading.Event())
    wait_for(lambda: events.messages, what="the context event")
    (zone,) = events.messages
    assert zone.zone == "stage" and zone.seq > 900 and replayer.skipped == 0


def test_a_loop_numbers_each_pass_above_the_last(
    room: Callable[[str], Deployment], sessions: Callable[[], zenoh.Session], tmp_path: Path
) -> None:
    target = room("replay")
    recording = an_old_recording(tmp_path / "old.jsonl", start=time.time() - 5.0, context=False)
    listener = sessions()
    poses = Collected(listener, "lab/replay/objects/*/pose", Pose)
    replayer = Replayer(target, recording, prefix="lab/replay", loop=True, speed=50.0)
    stop = threading.Event()
    with replayer.start(sessions()):
        runner = threading.Thread(target=replayer.run, args=(stop,))
        runner.start()
        wait_for(lambda: len(poses.messages) >= 6, what="three passes")
        stop.set()
        runner.join(10.0)
    seqs = [p.seq for p in poses.messages]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert replayer.passes >= 3 and "passes" in replayer.summary()


def test_a_recording_cut_by_a_crash_replays_to_its_last_whole_record(
    room: Callable[[str], Deployment], sessions: Callable[[], zenoh.Session], tmp_path: Path
) -> None:
    recording = an_old_recording(tmp_path / "old.jsonl", start=time.time() - 5.0, context=False)
    text = recording.read_bytes()
    lines = text.splitlines(keepends=True)
    cut = b"".join(lines[:4]) + lines[4][:40]  # the header, a token, a pose, an event, and half of the next pose
    recording.write_bytes(cut)
    listener = sessions()
    poses = Collected(listener, "lab/replay/objects/*/pose", Pose)
    replayer = Replayer(room("replay"), recording, prefix="lab/replay", speed=10.0)
    with replayer.start(sessions()):
        wait_for(lambda: listener.liveliness().get("lab/replay/agents/replayer/main", timeout=1.0), what="a route")
        replayer.run(threading.Event())
    assert replayer.samples == 2 and replayer.recording.cut
    assert "cut in its last line" in replayer.summary()
    wait_for(lambda: len(poses.messages) == 1, what="the one whole pose")


def test_a_replay_into_a_live_room_is_refused(
    room: Callable[[str], Deployment], sessions: Callable[[], zenoh.Session], tmp_path: Path
) -> None:
    live = room("smart-room")
    recording = an_old_recording(tmp_path / "old.jsonl", start=time.time() - 5.0)
    agent_session = sessions()
    token = agent_session.liveliness().declare_token(live.keys.agent("object", "tv"))
    try:
        session = sessions()
        wait_for(
            lambda: list(session.liveliness().get(live.keys.agent("object", "tv"), timeout=1.0)), what="tv's token"
        )
        replayer = Replayer(live, recording)  # into the recording's own prefix, where tv's agent is live
        with pytest.raises(ReplayRefused) as refused:
            replayer.start(session)
        assert "a room is live on lab/smart-room (lab/smart-room/agents/object/tv)" in str(refused.value)
        assert "Replay into another prefix with --prefix lab/replay, or stop that room first" in str(refused.value)
        assert not replayer.started
    finally:
        token.undeclare()


def test_a_line_that_is_no_record_stops_the_replay_naming_its_line(
    room: Callable[[str], Deployment], tmp_path: Path
) -> None:
    recording = an_old_recording(tmp_path / "old.jsonl", start=time.time() - 5.0)
    lines = recording.read_bytes().splitlines(keepends=True)
    lines[2] = (
        b'{"record":"sample","time":1.0,"key":"lab/smart-room/objects/*/pose","kind":"put","encoding":"","hlc":"","payload":""}\n'
    )
    recording.write_bytes(b"".join(lines))
    replayer = Replayer(room("replay"), recording, prefix="lab/replay")
    with pytest.raises(Exception, match=r"old.jsonl: line 3: key 'lab/smart-room/objects/\*/pose' is not concrete"):
        list(replayer.recording.records())


def test_a_sample_of_no_object_id_stops_the_replay_naming_the_file(
    room: Callable[[str], Deployment], sessions: Callable[[], zenoh.Session], tmp_path: Path
) -> None:
    start = time.time() - 5.0
    bad = pose(1, start + 0.1, hlc_at(start + 0.1))
    recording = write_recording(
        tmp_path / "odd.jsonl",
        [sample_record(start + 0.1, "lab/smart-room/objects/a b/pose", codec.encode(bad), encoding=POSE, hlc=bad.hlc)],
        start=start,
    )
    replayer = Replayer(room("replay"), recording, prefix="lab/replay", speed=10.0)
    with (
        replayer.start(sessions()),
        pytest.raises(
            RecordingFileError, match=r"odd\.jsonl: a sample on 'lab/smart-room/objects/a b/pose' is of no object"
        ),
    ):
        replayer.run(threading.Event())
    assert replayer.samples == 0
