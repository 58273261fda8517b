"""The sample checks one by one: each bad field, time or id is refused with its own reason, good samples pass."""

from __future__ import annotations

import msgspec
import pytest

from roomsense.protocol.deployment import parse_deployment
from roomsense.protocol.messages import ObjectMoved, PlayerEntered, Pose, ReaderDown
from roomsense.protocol.validation import RoomBounds, SampleRefused, SampleValidator, reasons, stamp_of

from .conftest import NOW, ROOM, SOURCE, hlc, payload, pose

VALIDATOR = SampleValidator(ROOM)


def refused(call: object, *args: object, **kwargs: object) -> SampleRefused:
    with pytest.raises(SampleRefused) as caught:
        call(*args, **kwargs)  # type: ignore[operator]
    return caught.value


def test_the_smart_rooms_bounds_hold_its_carpet_and_zones_plus_the_margin() -> None:
    assert RoomBounds.of(ROOM) == RoomBounds(-100.0, 400.0, -100.0, 420.0)
    assert "x in [-100, 400], y in [-100, 420] cm" in VALIDATOR.bounds.describe()


def test_bounds_follow_a_turned_carpet_floors_and_tag_grids() -> None:
    text = """
site = "lab"
room = "r"
[validation]
bounds_margin_cm = 10.0
[[carpets]]
id = "c"
pad_width = 60.0
pad_height = 60.0
tag_width = 8.5
tag_height = 5.5
pads_m = 2
pads_n = 1
columns = 7
rows = 11
origin = [500.0, 0.0]
axis = [0.0, 1.0]
[[tag_grids]]
id = "g"
length = 1200.0
width = 800.0
spacing = 100.0
origin = [0.0, 1000.0]
"""
    # the carpet's x axis points along the room's y: it covers x 440..500, y 0..120
    assert RoomBounds.of(parse_deployment(text)) == RoomBounds(-10.0, 1210.0, -10.0, 1810.0)
    assert not RoomBounds.of(parse_deployment('site = "lab"\nroom = "r"\n')).bounded


def test_a_good_pose_passes() -> None:
    decoded = VALIDATOR.decode(payload(pose()), Pose, object_id="stand", noun="pose")
    VALIDATOR.check_object("stand")
    VALIDATOR.check_pose(decoded, NOW, NOW - 0.5)


@pytest.mark.parametrize(
    ("fields", "reason"),
    [
        ({"seq": -5}, reasons.SEQ),
        ({"seq": 2**63}, reasons.SEQ),
        ({"heading": 720.0}, reasons.HEADING),
        ({"heading": -0.5}, reasons.HEADING),
        ({"sigma_xy": -5.0}, reasons.SIGMA),
        ({"sigma_heading": -1.0}, reasons.SIGMA),
        ({"x": 2e9}, reasons.BOUNDS),
        ({"readers": tuple(f"R{i}" for i in range(65))}, reasons.OVERSIZED),
        ({"readers": ("R" * 129,)}, reasons.OVERSIZED),
        ({"quality": tuple("x" for _ in range(65))}, reasons.OVERSIZED),
        ({"estimator": "e" * 33}, reasons.OVERSIZED),
        ({"hlc": "1" * 65}, reasons.OVERSIZED),
        ({"room": "r" * 129}, reasons.OVERSIZED),
        ({"object": ""}, reasons.BAD_ID),
    ],
)
def test_decode_time_limits_name_their_reason(fields: dict[str, object], reason: str) -> None:
    bad = msgspec.structs.replace(pose(), **fields)
    assert refused(VALIDATOR.decode, payload(bad), Pose).reason == reason


def test_a_payload_over_the_limit_is_refused_before_it_is_decoded() -> None:
    huge = payload(pose(readers=("R" * 1_000_000,)))
    why = refused(VALIDATOR.decode, huge, Pose)
    assert (
        why.reason == reasons.TOO_LARGE
        and "payload of 1,000,2" in str(why)
        and "max_payload_bytes (65,536)" in str(why)
    )
    flags = payload(pose(quality=tuple("q" for _ in range(100_000))))
    assert refused(VALIDATOR.decode, flags, Pose).reason == reasons.TOO_LARGE
    assert refused(VALIDATOR.decode, b"\xff" * 70_000, Pose).reason == reasons.TOO_LARGE


def test_malformed_payloads_are_undecodable() -> None:
    for raw in (b"not json", b'{"type": "pose", "object": "stand", "seq": "one"}', b"[1, 2]"):
        assert refused(VALIDATOR.decode, raw, Pose).reason == reasons.UNDECODABLE
    why = refused(VALIDATOR.decode, payload(pose("tv")), Pose, object_id="stand", noun="pose")
    assert why.reason == reasons.UNDECODABLE and str(why) == "pose of 'tv' published under object 'stand'"


def test_seq_ahead_of_the_receivers_clock_in_ms_is_a_lie() -> None:
    VALIDATOR.check_pose(pose(seq=int(NOW * 1000) + 9_000), NOW, None)  # within future_skew_s (10 s)
    why = refused(VALIDATOR.check_pose, pose(seq=2**62), NOW, None)
    assert why.reason == reasons.SEQ and "ahead of what any agent can have counted" in str(why)


def test_time_against_the_receivers_clock_and_the_samples_timestamp() -> None:
    assert refused(VALIDATOR.check_pose, pose(time=4e9), NOW, None).reason == reasons.TIME
    assert refused(VALIDATOR.check_pose, pose(time=NOW + 11), NOW, None).reason == reasons.TIME
    old = pose(time=NOW - 601)
    assert refused(VALIDATOR.check_pose, old, NOW, None).reason == reasons.TIME
    VALIDATOR.check_pose(old, NOW, None, live=False)  # replayed history may be old
    assert refused(VALIDATOR.check_pose, pose(time=NOW), NOW, NOW - 30).reason == reasons.TIMESTAMP
    assert refused(VALIDATOR.check_pose, pose(time=NOW), NOW, NOW + 30).reason == reasons.TIMESTAMP
    VALIDATOR.check_pose(pose(time=NOW), NOW, NOW - 9)


def test_places_outside_the_room_are_refused() -> None:
    VALIDATOR.check_pose(pose(x=-100.0, y=420.0), NOW, None)  # on the edge of the margin
    for x, y in ((-99999.0, 1e9), (401.0, 0.0), (0.0, -101.0)):
        why = refused(VALIDATOR.check_pose, pose(x=x, y=y), NOW, None)
        assert why.reason == reasons.BOUNDS and "outside the room" in str(why)


def test_events_carry_their_pose_checked() -> None:
    event = ObjectMoved(object="stand", seq=int(NOW * 1000), time=NOW, pose=pose(x=9999.0))
    assert refused(VALIDATOR.check_event, event, NOW, None).reason == reasons.BOUNDS
    other = ObjectMoved(object="stand", seq=int(NOW * 1000), time=NOW, pose=pose("tv"))
    assert refused(VALIDATOR.check_event, other, NOW, None).reason == reasons.UNDECODABLE
    down = ReaderDown(object="stand", seq=int(NOW * 1000), time=NOW, reader="R1", reason="x" * 3000)
    assert refused(VALIDATOR.decode, payload(down), ReaderDown).reason == reasons.OVERSIZED
    floor = PlayerEntered(object="ada", seq=3, time=NOW + 60, floor="f1", tile=2, tag="T")
    assert refused(VALIDATOR.check_event, floor, NOW, None).reason == reasons.TIME


def test_object_ids_listed_ad_hoc_or_refused() -> None:
    VALIDATOR.check_object("tv")
    why = refused(VALIDATOR.check_object, "ghost")
    assert why.reason == reasons.UNKNOWN_OBJECT and "ad_hoc_objects = true" in str(why)
    assert refused(VALIDATOR.check_object, "ghost").reason == reasons.UNKNOWN_OBJECT  # the verdict is kept
    ad_hoc = SampleValidator(
        msgspec.structs.replace(ROOM, validation=msgspec.structs.replace(ROOM.validation, ad_hoc_objects=True))
    )
    ad_hoc.check_object("ghost")
    assert refused(ad_hoc.check_object, "a b").reason == reasons.BAD_ID


def test_stamps_are_read_from_zenoh_timestamps() -> None:
    parsed = stamp_of(hlc(NOW + 0.25))
    assert parsed is not None
    seconds, source = parsed
    assert seconds == pytest.approx(NOW + 0.25) and source == SOURCE
    assert stamp_of("7718518949858149850/b7ca3b6450a6437ccf4319f73713b11d") == (
        pytest.approx(1797107733.26),
        "b7ca3b6450a6437ccf4319f73713b11d",
    )
    for text in ("", "no-slash", "abc/def", "1/", "9" * 25 + "/ab"):
        assert stamp_of(text) is None
