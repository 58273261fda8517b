"""Random poses, well-typed and ill-typed, against the validator: nothing invalid passes, nothing valid is refused.

The test holds its own statement of what a valid pose is (:func:`valid`), written from the
protocol's rules rather than from the validator's code, and compares the two on every example.
"""

from __future__ import annotations

import json
import math
from typing import Any

from hypothesis import event, given, settings
from hypothesis import strategies as st

from roomsense.protocol.messages import Pose
from roomsense.protocol.validation import Admission, SampleRefused, SampleValidator, reasons, stamp_of

from .conftest import NOW, ROOM, SOURCE, hlc

VALIDATOR = SampleValidator(ROOM)
ADMISSION = Admission(ROOM)
"""The bulk path (:meth:`Admission.live_pose`): every listed object's token lives, spoken for by ``SOURCE``."""
FUTURE, PAST = ROOM.validation.future_skew_s, ROOM.validation.past_skew_s
MAX_PAYLOAD = ROOM.validation.max_payload_bytes
LISTED = ("stand", "tv", "board-1", "board-2")
MISSING = object()
"""A field left out of the payload."""

anything = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=8),
    st.lists(st.integers(), max_size=3),
)
"""Ill-typed values: any JSON value."""


def near(low: float, high: float) -> st.SearchStrategy[float]:
    """Floats in and just around ``[low, high]``."""
    span = high - low
    return st.floats(min_value=low - span / 4, max_value=high + span / 4, allow_nan=False)


names = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=140)
name_lists = st.lists(names, max_size=70)
good_names = st.text(max_size=32)
good_lists = st.lists(good_names, max_size=6)

FIELDS: dict[str, tuple[st.SearchStrategy[Any], st.SearchStrategy[Any]]] = {
    "object": (st.sampled_from(LISTED), st.sampled_from(("ghost", "")) | anything),
    "seq": (
        st.integers(min_value=0, max_value=int(NOW * 1000)),
        st.integers(min_value=-10, max_value=int((NOW + 2 * FUTURE) * 1000)) | st.integers(max_value=2**65) | anything,
    ),
    "time": (st.floats(min_value=NOW - 5.0, max_value=NOW), near(NOW - 2 * PAST, NOW + 2 * FUTURE) | anything),
    "x": (st.floats(min_value=0.0, max_value=300.0), near(-300.0, 600.0) | st.floats(allow_nan=False) | anything),
    "y": (st.floats(min_value=0.0, max_value=180.0), near(-300.0, 600.0) | anything),
    "heading": (st.none() | st.floats(min_value=0.0, max_value=359.9), near(-90.0, 450.0) | anything),
    "sigma_xy": (st.floats(min_value=0.0, max_value=20.0), near(-10.0, 50.0) | st.just(2e9) | anything),
    "sigma_heading": (st.none() | st.floats(min_value=0.0, max_value=20.0), near(-10.0, 50.0) | anything),
    "readers": (good_lists, name_lists | anything),
    "estimator": (good_names, names | anything),
    "hlc": (good_names, names | anything),
    "quality": (good_lists, name_lists | anything),
    "room": (good_names, names | anything),
}
"""Per field: values that keep the rules, and values that may break them (or any JSON value)."""
OPTIONAL = {"hlc", "quality", "room"}


def number(value: Any) -> bool:
    return type(value) in (int, float) and math.isfinite(value)


def bounded_text(value: Any, longest: int) -> bool:
    return type(value) is str and len(value) <= longest


def bounded_texts(value: Any, longest: int) -> bool:
    return type(value) is list and len(value) <= 64 and all(bounded_text(v, longest) for v in value)


def valid(values: dict[str, Any], key_object: str, stamp: float, size: int) -> bool:
    """The protocol's rules for a live pose of ``key_object``, received at ``NOW``, stamped ``stamp``."""
    if size > MAX_PAYLOAD:
        return False
    if any(values[name] is MISSING for name in FIELDS if name not in OPTIONAL):
        return False
    get = values.get
    obj, seq, t, x, y = get("object"), get("seq"), get("time"), get("x"), get("y")
    if not (type(obj) is str and obj == key_object and obj in LISTED):
        return False
    if not (type(seq) is int and 0 <= seq <= 2**63 - 1 and seq <= (NOW + FUTURE) * 1000):
        return False
    if not (number(t) and 0 <= t <= NOW + FUTURE and t >= NOW - PAST and abs(t - stamp) <= FUTURE):
        return False
    if not (number(x) and number(y) and -100 <= x <= 400 and -100 <= y <= 420):
        return False
    heading, sigma_heading = get("heading"), get("sigma_heading")
    if not (heading is None or (number(heading) and 0 <= heading <= 360)):
        return False
    if not (number(get("sigma_xy")) and 0 <= get("sigma_xy") <= 1e9):
        return False
    if not (sigma_heading is None or (number(sigma_heading) and 0 <= sigma_heading <= 1e9)):
        return False
    if not (bounded_texts(get("readers"), 128) and bounded_text(get("estimator"), 32)):
        return False
    return (
        (values["hlc"] is MISSING or bounded_text(values["hlc"], 64))
        and (values["quality"] is MISSING or bounded_texts(values["quality"], 128))
        and (values["room"] is MISSING or bounded_text(values["room"], 128))
    )


def judged(payload: bytes, key_object: str, stamp: float) -> bool:
    """The validator's verdict: True when the pose passes every check."""
    try:
        VALIDATOR.check_object(key_object)
        pose = VALIDATOR.decode(payload, Pose, object_id=key_object, noun="pose")
        VALIDATOR.check_pose(pose, NOW, stamp)
    except SampleRefused as refused:
        assert refused.reason in reasons.REASONS
        return False
    return True


def admitted(payload: bytes, key_object: str, stamp_text: str) -> bool:
    """The bulk path's verdict on the same sample."""
    if not ADMISSION.sources.alive("stand"):
        for object_id in LISTED:
            ADMISSION.token("object", object_id, True, NOW)
            ADMISSION.sources.bind(object_id, SOURCE, NOW)
    try:
        return ADMISSION.live_pose(key_object, payload, Pose, "json", stamp_text, NOW) is not None
    except SampleRefused as refused:
        assert refused.reason in reasons.REASONS
        return False


@st.composite
def poses(draw: st.DrawFn) -> tuple[dict[str, Any], str, float]:
    """Mostly good fields, some broken or missing: many examples are valid, many break one rule."""
    values: dict[str, Any] = {}
    for name, (good, bad) in FIELDS.items():
        pick = draw(st.integers(0, 19))
        values[name] = MISSING if pick == 0 else draw(bad) if pick <= 2 else draw(good)
    key_object = (
        values["object"]
        if draw(st.integers(0, 9)) and values["object"] in LISTED
        else draw(st.sampled_from((*LISTED, "ghost")))
    )
    drawn = draw(near(NOW - 2 * FUTURE, NOW + 2 * FUTURE) | st.floats(min_value=NOW - 5.0, max_value=NOW))
    return values, key_object, drawn


def encoded(values: dict[str, Any]) -> bytes:
    body = {"type": "pose", **{name: value for name, value in values.items() if value is not MISSING}}
    return json.dumps(body, ensure_ascii=False).encode()


@settings(max_examples=3000, deadline=None)
@given(poses())
def test_random_poses_are_judged_as_the_rules_say(example: tuple[dict[str, Any], str, float]) -> None:
    values, key_object, drawn = example
    stamp_text = hlc(drawn)
    stamp = stamp_of(stamp_text)[0]  # type: ignore[index]  # the time the timestamp holds, to its 2^-32 s
    payload = encoded(values)
    expected = valid(values, key_object, stamp, len(payload))
    event("valid" if expected else "invalid")
    assert judged(payload, key_object, stamp) == expected, payload[:300]
    assert admitted(payload, key_object, stamp_text) == expected, payload[:300]


@st.composite
def good_poses(draw: st.DrawFn) -> tuple[dict[str, Any], float]:
    t = draw(st.floats(min_value=NOW - PAST, max_value=NOW + FUTURE))
    values = {
        "object": draw(st.sampled_from(LISTED)),
        "seq": draw(st.integers(min_value=0, max_value=int((NOW + FUTURE) * 1000))),
        "time": t,
        "x": draw(st.floats(min_value=-100.0, max_value=400.0)),
        "y": draw(st.floats(min_value=-100.0, max_value=420.0)),
        "heading": draw(st.none() | st.floats(min_value=0.0, max_value=360.0)),
        "sigma_xy": draw(st.floats(min_value=0.0, max_value=1e9)),
        "sigma_heading": draw(st.none() | st.floats(min_value=0.0, max_value=1e9)),
        "readers": draw(st.lists(st.text(max_size=128), max_size=64)),
        "estimator": draw(st.text(max_size=32)),
        "hlc": draw(st.text(max_size=64)),
        "quality": draw(st.lists(st.text(max_size=128), max_size=8)),
        "room": draw(st.text(max_size=128)),
    }
    stamp = draw(st.floats(min_value=t - FUTURE, max_value=min(t + FUTURE, NOW + FUTURE)))
    return values, stamp


@settings(max_examples=1000, deadline=None)
@given(good_poses())
def test_every_valid_pose_passes(example: tuple[dict[str, Any], float]) -> None:
    values, stamp = example
    payload = encoded(values)
    if len(payload) <= MAX_PAYLOAD:
        assert judged(payload, values["object"], stamp), payload[:300]
        stamp_text = hlc(stamp)
        if abs(values["time"] - stamp_of(stamp_text)[0]) <= FUTURE:  # type: ignore[index]
            assert admitted(payload, values["object"], stamp_text), payload[:300]
