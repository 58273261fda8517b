"""The retimer: recorded messages made live, each field shifted as the validation of every receiver expects."""

from __future__ import annotations

import msgspec
from hypothesis import given, settings
from hypothesis import strategies as st

from roomsense.agents.recording.retime import POSE_ENCODINGS, POSE_WIRE, Retimer
from roomsense.protocol import codec
from roomsense.protocol.messages import ObjectMoved, Pose

NEW_HLC = "7719605938717370876/00000000000000000000000000000abc"
POSE_JSON = "application/json;roomsense/pose"


def test_an_events_pose_takes_the_new_hlc_of_its_pose_sample() -> None:
    retimer = Retimer(room="replay", recorded_room="smart-room")
    retimer.new_pass(500)
    recorded_hlc = f"{int(100.0 * 2**32)}/{'a' * 32}"
    pose = Pose(
        object="stand", seq=7, time=100.0, x=1.0, y=2.0, heading=0.0, sigma_xy=1.0, sigma_heading=1.0,
        readers=("R1",), estimator="rigid", hlc=recorded_hlc, room="smart-room",
    )  # fmt: skip
    replayed = codec.decode(retimer.rewrite(codec.encode(pose), POSE_JSON, 100.0, NEW_HLC, 700.0, True), Pose)
    event = ObjectMoved(object="stand", seq=8, time=100.01, pose=pose, distance=3.0, turn=0.0, hlc=recorded_hlc)
    other_hlc = "7719605938717370999/00000000000000000000000000000abc"
    moved = codec.decode(
        retimer.rewrite(codec.encode(event), codec.encoding_for(event), 100.01, other_hlc, 700.02, True), ObjectMoved
    )
    assert (replayed.seq, replayed.time, replayed.hlc, replayed.room) == (507, 700.0, NEW_HLC, "replay")
    assert moved.pose == replayed and (moved.seq, moved.hlc) == (508, other_hlc)
    assert abs(moved.time - 700.02) < 1e-9


def test_a_payload_of_another_shape_is_decoded_or_left_as_it_is() -> None:
    retimer = Retimer()
    pose = Pose(object="a", seq=1, time=10.0, x=0.0, y=0.0, heading=None, sigma_xy=0.0, sigma_heading=None,
                readers=(), estimator="e")  # fmt: skip
    spaced = msgspec.json.format(codec.encode(pose), indent=1)  # not compact: the decoding path
    assert codec.decode(retimer.rewrite(spaced, POSE_JSON, 10.0, NEW_HLC, 12.0, False), Pose).time == 12.0
    assert retimer.rewrite(b"\x00 not json", POSE_JSON, 10.0, NEW_HLC, 12.0, False) == b"\x00 not json"
    assert retimer.rewrite(b"plain", "text/plain", 10.0, NEW_HLC, 12.0, False) == b"plain"


text = st.text(max_size=12)
poses = st.builds(
    Pose,
    object=st.from_regex(r"[a-z0-9_.-]{1,12}", fullmatch=True),
    seq=st.integers(0, 2**62),
    time=st.floats(0.0, 2e9, allow_nan=False),
    x=st.floats(-1e4, 1e4, allow_nan=False),
    y=st.floats(-1e4, 1e4, allow_nan=False),
    heading=st.one_of(st.none(), st.floats(0.0, 360.0)),
    sigma_xy=st.floats(0.0, 100.0),
    sigma_heading=st.one_of(st.none(), st.floats(0.0, 100.0)),
    readers=st.lists(text, max_size=4).map(tuple),
    estimator=text,
    hlc=st.one_of(st.just(""), st.from_regex(r"[0-9]{1,20}/[0-9a-f]{32}", fullmatch=True)),
    quality=st.lists(text, max_size=3).map(tuple),
    room=st.sampled_from(["", "smart-room", "hall"]),
)


@settings(max_examples=200, deadline=None)
@given(poses, st.floats(-1e3, 1e6, allow_nan=False), st.booleans(), st.sampled_from(["json", "msgpack"]))
def test_a_pose_rewritten_untyped_says_what_the_typed_rewrite_says(
    pose: Pose, offset: float, shift: bool, fmt: codec.Format
) -> None:
    assert codec.encode(codec.decode(codec.encode(pose, fmt), POSE_WIRE, fmt), fmt) == codec.encode(pose, fmt)
    untyped, typed = (
        Retimer(room="replay", recorded_room="smart-room"),
        Retimer(room="replay", recorded_room="smart-room"),
    )
    untyped.new_pass(1000)
    typed.new_pass(1000)
    encoding = codec.encoding_for(pose, fmt)
    assert encoding in POSE_ENCODINGS
    recorded, stamp = pose.time, pose.time + offset
    fast = untyped.rewrite(codec.encode(pose, fmt), encoding, recorded, NEW_HLC, stamp, shift)
    slow = typed.rewrite(codec.encode(pose, fmt), encoding + ";v=1", recorded, NEW_HLC, stamp, shift)
    assert codec.decode(fast, Pose, fmt) == codec.decode(slow, Pose, fmt)
    assert (untyped.seq_low, untyped.seq_high) == (typed.seq_low, typed.seq_high)
