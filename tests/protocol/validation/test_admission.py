"""Admission: checks, then sources; samples held until their token comes, refused when it does not; replays."""

from __future__ import annotations

import msgspec
import pytest

from roomsense.protocol.messages import ObjectPlaced, ZoneEntered
from roomsense.protocol.validation import Admission, SampleRefused, reasons, source_id

from .conftest import NOW, OTHER, ROOM, SOURCE, hlc, pose


def refusal(call: object, *args: object, **kwargs: object) -> str:
    with pytest.raises(SampleRefused) as caught:
        call(*args, **kwargs)  # type: ignore[operator]
    return caught.value.reason


def test_a_sample_before_its_token_is_held_and_counts_when_the_token_comes() -> None:
    admission = Admission(ROOM, hold_s=3.0)
    first, second = pose(seq=1), pose(seq=2)
    assert admission.pose("stand", first, hlc(), NOW, key="k", item="row-1") is False
    assert admission.pose("stand", second, hlc(source=OTHER), NOW, key="k", item="row-2") is False
    assert admission.held == 2
    released = admission.token("object", "stand", True, NOW + 1)
    assert released.accepted == [(first, "row-1")]  # the first source binds; the other one is refused
    assert [(key, why.reason) for key, why in released.refused] == [("k", reasons.SPOOFED)]
    assert admission.held == 0
    assert admission.pose("stand", pose(seq=3), hlc(), NOW + 1) is True


def test_held_samples_whose_token_does_not_come_are_refused() -> None:
    admission = Admission(ROOM, hold_s=3.0)
    assert admission.pose("tv", pose("tv"), hlc(), NOW, key="tv-key") is False
    assert admission.expire(NOW + 1) == []
    assert refusal(admission.pose, "tv", pose("tv"), hlc(), NOW + 3.5) == reasons.NO_AGENT  # the wait is over
    expired = admission.expire(NOW + 3.5)
    assert [(key, why.reason) for key, why in expired] == [("tv-key", reasons.NO_AGENT)]
    assert admission.held == 0
    assert admission.token("object", "tv", True, NOW + 4).accepted == []


def test_the_held_samples_are_bounded() -> None:
    admission = Admission(ROOM, max_held=2)
    admission.pose("stand", pose(), hlc(), NOW)
    admission.pose("tv", pose("tv"), hlc(), NOW)
    assert refusal(admission.pose, "board-1", pose("board-1"), hlc(), NOW) == reasons.NO_AGENT


def test_checks_come_before_sources() -> None:
    admission = Admission(ROOM)
    admission.token("object", "stand", True, NOW)
    assert admission.pose("stand", pose(), hlc(), NOW)
    assert refusal(admission.pose, "stand", pose(seq=2**62, time=4e9), hlc(source=OTHER), NOW) == reasons.SEQ
    assert refusal(admission.pose, "stand", pose(x=1.0, y=1.0), hlc(source=OTHER), NOW) == reasons.SPOOFED
    assert refusal(admission.pose, "ghost", pose("ghost"), hlc(), NOW) == reasons.UNKNOWN_OBJECT
    assert refusal(admission.pose, "stand", pose(), "", NOW) == reasons.NO_TIMESTAMP
    assert refusal(admission.pose, "stand", pose(), "not-a-timestamp", NOW) == reasons.NO_TIMESTAMP
    placed = ObjectPlaced(object="stand", seq=int(NOW * 1000), time=NOW, pose=pose(), hlc=hlc())
    assert admission.event("stand", placed, hlc(), NOW) is True
    admission.stream_event(ZoneEntered(object="stand", seq=5, time=NOW, zone="stage"), hlc(), NOW)
    late = ZoneEntered(object="stand", seq=5, time=NOW - 700, zone="stage")
    assert refusal(admission.stream_event, late, hlc(NOW - 700), NOW) == reasons.TIME
    assert admission.stats()["conflicts"]["stand"]["others"] == {OTHER: 1}


def test_replayed_messages_come_from_the_session_that_published_them() -> None:
    admission = Admission(ROOM)
    old = pose(time=NOW - 3600, seq=int((NOW - 3600) * 1000), hlc=hlc(NOW - 3600))
    admission.replayed("stand", old, NOW, replier=SOURCE)  # old is fine for a replay
    admission.replayed("stand", old, NOW)  # an unknown replier: the checks only
    assert refusal(admission.replayed, "stand", old, NOW, replier=OTHER) == reasons.SPOOFED
    assert refusal(admission.replayed, "tv", old, NOW, replier=SOURCE) == reasons.UNDECODABLE
    admission.token("object", "stand", True, NOW)
    admission.pose("stand", pose(), hlc(source=OTHER), NOW)  # OTHER speaks for stand now
    assert refusal(admission.replayed, "stand", old, NOW, replier=SOURCE) == reasons.SPOOFED
    future = msgspec.structs.replace(old, time=NOW + 3600, hlc=hlc(NOW + 3600, OTHER))
    assert refusal(admission.replayed, "stand", future, NOW, replier=OTHER) == reasons.TIME


def test_repliers_are_read_from_zenoh_ids_or_their_text() -> None:
    assert source_id(f"EntityGlobalId {{ zid: {SOURCE}, eid: 6 }}") == SOURCE
    assert source_id(SOURCE) == SOURCE
    assert source_id(None) == "" and source_id("") == ""
