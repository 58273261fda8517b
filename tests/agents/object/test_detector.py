"""The object agent's event logic and state ring, cycle by cycle."""

from __future__ import annotations

import pytest

from roomsense.agents.object.detector import EventDetector, turn_between
from roomsense.agents.object.ring import StateRing
from roomsense.protocol.messages import ObjectAppeared, ObjectLifted, ObjectMoved, ObjectPlaced, Pose, ReaderDown


def pose(x: float, y: float, heading: float | None = 0.0, seq: int = 0) -> Pose:
    return Pose(
        object="o",
        seq=seq,
        time=0.0,
        x=x,
        y=y,
        heading=heading,
        sigma_xy=1.0,
        sigma_heading=1.0,
        readers=("R1",),
        estimator="rigid",
    )


def kinds(events) -> list[type]:
    return [event.kind for event in events]


def test_turn_between_wraps() -> None:
    assert turn_between(350.0, 10.0) == pytest.approx(20.0)
    assert turn_between(10.0, 350.0) == pytest.approx(20.0)
    assert turn_between(None, 10.0) == 0.0


def test_appear_move_place_lift_appear() -> None:
    detector = EventDetector(moved_cm=2.0, moved_deg=3.0, placed_after_s=1.0, lifted_after_scans=3, window=1)
    assert kinds(detector.observe(0.0, pose(10, 10), any_read=True)) == [ObjectAppeared]
    assert kinds(detector.observe(0.1, pose(11, 10), any_read=True)) == []
    moved = detector.observe(0.2, pose(13, 10), any_read=True)
    assert kinds(moved) == [ObjectMoved]
    assert moved[0].fields["distance"] == pytest.approx(3.0)
    assert kinds(detector.observe(0.3, pose(13, 10, 5.0), any_read=True)) == [ObjectMoved]
    assert kinds(detector.observe(1.0, pose(13, 10, 5.0), any_read=True)) == []
    placed = detector.observe(1.3, pose(13.5, 10, 5.0), any_read=True)
    assert kinds(placed) == [ObjectPlaced]
    assert placed[0].fields["pose"].x == 13.5
    assert kinds(detector.observe(2.5, pose(13, 10, 5.0), any_read=True)) == []
    assert kinds(detector.observe(2.6, None, any_read=False)) == []
    assert kinds(detector.observe(2.7, None, any_read=False)) == []
    lifted = detector.observe(2.8, None, any_read=False)
    assert kinds(lifted) == [ObjectLifted]
    assert lifted[0].fields["last"].x == 13
    assert kinds(detector.observe(2.9, None, any_read=False)) == []
    assert kinds(detector.observe(3.0, pose(50, 50), any_read=True)) == [ObjectAppeared]


def test_a_single_jumpy_pose_is_not_a_move_but_a_real_move_is() -> None:
    detector = EventDetector(moved_cm=2.0, moved_deg=3.0, window=3, sigma_factor=2.0)
    detector.observe(0.0, pose(10, 10), any_read=True)
    detector.observe(0.1, pose(10, 10), any_read=True)
    assert kinds(detector.observe(0.2, pose(18.5, 10), any_read=True)) == [], "one neighbour read"
    assert kinds(detector.observe(0.3, pose(10, 10, 350.0), any_read=True)) == [], "one heading flip"
    assert kinds(detector.observe(0.4, pose(10, 10), any_read=True)) == []
    assert kinds(detector.observe(0.5, pose(30, 10), any_read=True)) == []
    moved = detector.observe(0.6, pose(31, 10), any_read=True)
    assert kinds(moved) == [ObjectMoved], "the move shows once the median has moved"
    assert moved[0].fields["pose"].x == 31 and moved[0].fields["distance"] == pytest.approx(20.0)


def test_headings_are_filtered_on_the_circle() -> None:
    detector = EventDetector(moved_deg=3.0, window=3)
    for step, heading in enumerate((359.0, 1.0, 359.5, 0.5)):
        found = detector.observe(0.1 * step, pose(10, 10, heading), any_read=True)
        assert ObjectMoved not in kinds(found)


def test_cycles_with_every_reader_down_do_not_lift() -> None:
    detector = EventDetector(lifted_after_scans=2)
    detector.observe(0.0, pose(1, 1), any_read=True)
    for step in range(5):
        assert detector.observe(0.1 * step, None, any_read=False, any_reader_up=False) == []
    assert detector.present


def test_reads_without_a_fix_keep_the_object_present() -> None:
    detector = EventDetector(lifted_after_scans=2)
    detector.observe(0.0, pose(1, 1), any_read=True)
    for step in range(5):
        assert detector.observe(0.1 * step, None, any_read=True) == []


def test_ring_keeps_the_last_messages_and_answers_since() -> None:
    ring = StateRing(4)
    for seq in range(1, 8):
        ring.append(pose(seq, 0, seq=seq) if seq % 2 else ReaderDown(object="o", seq=seq, time=0.0, reader="R1"))
    snapshot = ring.snapshot()
    assert [m.seq for m in snapshot["messages"]] == [4, 5, 6, 7]
    assert snapshot["pose"].seq == 7 and snapshot["seq"] == 7 and snapshot["oldest"] == 4
    assert snapshot["complete"]
    assert [m.seq for m in ring.snapshot(5)["messages"]] == [6, 7]
    assert ring.snapshot(3)["complete"]
    assert not ring.snapshot(2)["complete"]
    assert [m.seq for m in ring.snapshot(None, events_only=True)["messages"]] == [4, 6]
    with pytest.raises(ValueError, match="ring size"):
        StateRing(0)
