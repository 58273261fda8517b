"""Pose estimators: the paper's worked example, every reader pair, round trips, rejection, bad reads."""

from __future__ import annotations

import itertools
import math

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roomsense.protocol.codec import decode, encode
from roomsense.protocol.deployment import ObjectConfig, ReaderConfig
from roomsense.protocol.errors import EstimationError, GeometryError
from roomsense.protocol.estimators import (
    BadCellError,
    BadReadError,
    DuplicateReadError,
    LayoutError,
    NoFix,
    UnknownEstimatorError,
    UnknownReaderError,
    UnknownTagError,
    default_tolerance,
    estimate,
    estimate_batch,
    layout_of,
    solve,
)
from roomsense.protocol.estimators.paper import solve_paper
from roomsense.protocol.estimators.rigid import solve_rigid
from roomsense.protocol.geometry import CarpetFrame, nearest_tag, quantization
from roomsense.protocol.messages import CarpetCell, Pose, TagRead

from ..conftest import CARPET, STAND

Q = quantization(CARPET)
TOL = default_tolerance(CARPET)

WORKED = [("R1", (2, 1, 2, 11)), ("R2", (2, 1, 2, 3)), ("R3", (1, 1, 2, 2)), ("R4", (1, 2, 2, 1))]


def reads_of(items, time: float = 5.0) -> list[TagRead]:
    return [TagRead(reader=r, time=time, cell=CarpetCell(*cell)) for r, cell in items]


def rectangle(a: float = 40.0, b: float = 50.0, front: str = "+x") -> ObjectConfig:
    """Readers exactly at the corners of an A x B rectangle: the paper's formulas are exact for it.

    Corners are given in the front frame (forward, left) and turned into the object
    frame by the angle of its front axis.
    """
    corners = [(a / 2, -b / 2), (-a / 2, -b / 2), (-a / 2, b / 2), (a / 2, b / 2)]  # R1..R4
    turn = math.radians({"+x": 0.0, "+y": 90.0, "-x": 180.0, "-y": 270.0}[front])
    c, s = round(math.cos(turn)), round(math.sin(turn))
    readers = tuple(
        ReaderConfig(id=f"R{i + 1}", offset=(c * f - s * left, s * f + c * left)) for i, (f, left) in enumerate(corners)
    )
    return ObjectConfig(id="rect", a=a, b=b, readers=readers, front=front)  # type: ignore[arg-type]


def placed(obj: ObjectConfig, x: float, y: float, heading: float) -> list[tuple[float, float]]:
    """Exact room positions of the object's readers at a pose."""
    layout = layout_of(obj)
    theta = math.radians(heading - layout.front_deg)
    c, s = math.cos(theta), math.sin(theta)
    return [(x + c * ox - s * oy, y + s * ox + c * oy) for ox, oy in layout.offsets]


def angle_error(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


# ---------------------------------------------------------------- the paper's worked example


def test_paper_worked_example_to_the_digit() -> None:
    pose = estimate(STAND, CARPET, reads_of(WORKED), estimator="paper", seq=7, time=12.5)
    assert isinstance(pose, Pose)
    assert (pose.x, pose.y, pose.heading) == (42.75, 35.625, 90.0)
    assert pose.readers == ("R1", "R2", "R3", "R4")
    assert pose.estimator == "paper"
    assert (pose.object, pose.seq, pose.time) == ("stand", 7, 12.5)
    assert "untagged-cell" in pose.quality  # three of the example's cells are untagged in a checkerboard


def test_pose_survives_the_wire() -> None:
    pose = estimate(STAND, CARPET, reads_of(WORKED), estimator="paper")
    assert decode(encode(pose), Pose) == pose


# ---------------------------------------------------------------- every pair, exact geometry


PAIRS = list(itertools.combinations(range(4), 2))


@pytest.mark.parametrize("pair", PAIRS, ids=lambda p: f"R{p[0] + 1}R{p[1] + 1}")
@pytest.mark.parametrize("estimator", ["paper", "rigid"])
@pytest.mark.parametrize("heading", [0.0, 33.0, 90.0, 181.5, 300.0])
def test_every_two_reader_pair_recovers_an_exact_pose(pair, estimator: str, heading: float) -> None:
    obj = rectangle()
    layout = layout_of(obj)
    points = placed(obj, 150.0, 90.0, heading)
    chosen = [points[i] for i in pair]
    if estimator == "paper":
        result = solve_paper(layout, pair, chosen, sigma_q=Q.sigma)
    else:
        result = solve_rigid(layout, pair, chosen, sigma_q=Q.sigma, tolerance=TOL)
    assert not isinstance(result, NoFix)
    assert (result.x, result.y) == pytest.approx((150.0, 90.0), abs=1e-9)
    assert result.heading is not None
    assert angle_error(result.heading, heading) < 1e-9
    assert result.used == pair


@pytest.mark.parametrize("pair", PAIRS, ids=lambda p: f"R{p[0] + 1}R{p[1] + 1}")
def test_paper_pairs_on_the_stand_carry_the_papers_own_bias(pair) -> None:
    """The stand's readers are 41 x 47 cm apart, the paper's formulas use A = 49, B = 55."""
    layout = layout_of(STAND)
    points = placed(STAND, 150.0, 90.0, 90.0)
    paper = solve_paper(layout, pair, [points[i] for i in pair], sigma_q=Q.sigma)
    rigid = solve_rigid(layout, pair, [points[i] for i in pair], sigma_q=Q.sigma, tolerance=TOL)
    assert (rigid.x, rigid.y) == pytest.approx((150.0, 90.0), abs=1e-9)
    diagonal = pair in ((0, 2), (1, 3))
    error = math.dist((paper.x, paper.y), (150.0, 90.0))
    if diagonal:
        assert error < 1e-9  # eq. (4)/(5) is the midpoint
        assert angle_error(paper.heading, 90.0) == pytest.approx(
            abs(math.degrees(math.atan2(55, 49) - math.atan2(47, 41))), abs=1e-9
        )
    else:
        assert error == pytest.approx(4 * math.sqrt(2), abs=1e-9)  # (A - 41)/2 along, (B - 47)/2 across
        assert angle_error(paper.heading, 90.0) < 1e-9


def test_front_axis_sets_the_heading() -> None:
    for front in ("+x", "-x", "+y", "-y"):
        obj = rectangle(front=front)
        layout = layout_of(obj)
        points = placed(obj, 100.0, 80.0, 45.0)
        for result in (
            solve_paper(layout, range(4), points, sigma_q=Q.sigma),
            solve_rigid(layout, range(4), points, sigma_q=Q.sigma, tolerance=TOL),
        ):
            assert angle_error(result.heading, 45.0) < 1e-9, front
            assert (result.x, result.y) == pytest.approx((100.0, 80.0), abs=1e-9)


def test_three_reads_bias_the_paper_but_not_the_rigid_fit() -> None:
    layout = layout_of(STAND)
    points = placed(STAND, 150.0, 90.0, 0.0)
    paper = solve_paper(layout, (0, 1, 2), points[:3], sigma_q=Q.sigma)
    rigid = solve_rigid(layout, (0, 1, 2), points[:3], sigma_q=Q.sigma, tolerance=TOL)
    assert math.dist((paper.x, paper.y), (150, 90)) == pytest.approx(math.hypot(20.5, 23.5) / 3)
    assert math.dist((rigid.x, rigid.y), (150, 90)) < 1e-9


# ---------------------------------------------------------------- round trips through the carpet


def noiseless_reads(x: float, y: float, heading: float) -> tuple[list[TagRead], float]:
    """Each reader reads its nearest tag; returns the reads and the largest reader-to-tag distance."""
    reads, worst = [], 0.0
    for reader, (px, py) in zip(("R1", "R2", "R3", "R4"), placed(STAND, x, y, heading), strict=True):
        cell, distance = nearest_tag(CARPET, px, py)
        reads.append(TagRead(reader=reader, time=0.0, cell=cell))
        worst = max(worst, distance)
    return reads, worst


@settings(max_examples=150, deadline=None)
@given(x=st.floats(40, 260), y=st.floats(40, 140), heading=st.floats(0, 359.99))
def test_round_trip_within_the_quantization_bound(x: float, y: float, heading: float) -> None:
    reads, worst = noiseless_reads(x, y, heading)
    lever = math.hypot(20.5, 23.5)
    # The stand's offsets are centred, so the fitted centre is the mean of the read errors;
    # the heading error is bounded through the cross/dot sums of the fit.
    heading_bound = math.degrees(math.atan2(worst * lever, lever * lever - worst * lever))
    pose = estimate(STAND, CARPET, reads, tolerance=1e6)
    assert pose is not None
    assert math.dist((pose.x, pose.y), (x, y)) <= worst + 1e-9
    assert angle_error(pose.heading, heading) <= heading_bound + 1e-9
    paper = estimate(STAND, CARPET, reads, estimator="paper")
    assert math.dist((paper.x, paper.y), (x, y)) <= worst + 1e-9
    assert angle_error(paper.heading, heading) <= math.degrees(math.asin(min(1.0, 2 * worst / 41))) + 1e-9


@settings(max_examples=40, deadline=None)
@given(
    ox=st.floats(-200, 200),
    oy=st.floats(-200, 200),
    angle=st.floats(0, 359),
    x=st.floats(40, 260),
    y=st.floats(40, 140),
    heading=st.floats(0, 359.99),
)
def test_rotated_carpet_gives_the_same_pose_in_room_terms(ox, oy, angle, x, y, heading) -> None:
    carpet = msgspec.structs.replace(
        CARPET, origin=(ox, oy), axis=(math.cos(math.radians(angle)), math.sin(math.radians(angle)))
    )
    frame = CarpetFrame.of(carpet)
    reads, _ = noiseless_reads(x, y, heading)  # reads made on the unrotated carpet
    local = estimate(STAND, CARPET, reads, tolerance=1e6)
    room = estimate(STAND, carpet, reads, tolerance=1e6)
    assert (room.x, room.y) == pytest.approx(frame.to_room(local.x, local.y), abs=1e-6)
    assert angle_error(room.heading, frame.heading_to_room(local.heading)) < 1e-6


# ---------------------------------------------------------------- rejection and "no fix"


def test_one_wrong_read_of_four_is_rejected_and_named() -> None:
    reads, _ = noiseless_reads(150.0, 90.0, 30.0)
    wrong = TagRead(reader="R3", time=0.0, cell=CarpetCell(5, 3, 1, 1))
    pose = estimate(STAND, CARPET, [reads[0], reads[1], wrong, reads[3]])
    assert pose is not None
    assert "rejected:R3" in pose.quality
    assert pose.readers == ("R1", "R2", "R4")
    assert math.dist((pose.x, pose.y), (150.0, 90.0)) < Q.bound
    paper = estimate(STAND, CARPET, [reads[0], reads[1], wrong, reads[3]], estimator="paper")
    assert math.dist((paper.x, paper.y), (150.0, 90.0)) > 20  # the paper averages the wrong read in


def test_one_wrong_read_of_three_is_rejected() -> None:
    reads, _ = noiseless_reads(150.0, 90.0, 120.0)
    wrong = TagRead(reader="R2", time=0.0, cell=CarpetCell(1, 1, 1, 1))
    pose = estimate(STAND, CARPET, [reads[0], wrong, reads[2]])
    assert pose is not None
    assert pose.quality == ("rejected:R2",)
    assert math.dist((pose.x, pose.y), (150.0, 90.0)) < 2 * Q.bound


def test_two_reads_that_disagree_give_no_fix_not_an_error() -> None:
    reads, _ = noiseless_reads(150.0, 90.0, 0.0)
    wrong = TagRead(reader="R2", time=0.0, cell=CarpetCell(5, 3, 7, 11))
    result = solve(STAND, CARPET, [reads[0], wrong])
    assert isinstance(result, NoFix)
    assert "R1" in result.reason and "R2" in result.reason
    assert estimate(STAND, CARPET, [reads[0], wrong]) is None


def test_two_wrong_reads_of_four_give_no_fix() -> None:
    reads, _ = noiseless_reads(150.0, 90.0, 0.0)
    bad = [TagRead(reader="R2", time=0.0, cell=CarpetCell(5, 3, 7, 11)), TagRead("R3", 0.0, CarpetCell(1, 3, 1, 9))]
    assert isinstance(solve(STAND, CARPET, [reads[0], *bad, reads[3]]), NoFix)


def test_no_reads_is_no_fix() -> None:
    for estimator in ("rigid", "paper"):
        result = solve(STAND, CARPET, [], estimator=estimator)
        assert isinstance(result, NoFix) and result.reason == "no reads"


@pytest.mark.parametrize("estimator", ["rigid", "paper"])
def test_single_reader_fix_is_flagged_without_heading(estimator: str) -> None:
    pose = estimate(STAND, CARPET, reads_of(WORKED[2:3]), estimator=estimator)
    assert pose is not None
    assert (pose.x, pose.y) == (12.75, 8.25)
    assert pose.heading is None and pose.sigma_heading is None
    assert pose.quality == ("single-reader",)
    assert pose.sigma_xy >= math.hypot(20.5, 23.5)  # the centre may be anywhere at the reader's distance


def test_sigmas_grow_with_fewer_readers() -> None:
    reads, _ = noiseless_reads(150.0, 90.0, 10.0)
    four = estimate(STAND, CARPET, reads)
    two = estimate(STAND, CARPET, reads[:2])
    assert 0 < four.sigma_xy < two.sigma_xy
    assert 0 < four.sigma_heading < two.sigma_heading


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("read", "error", "words"),
    [
        (TagRead("R1", 0.0, CarpetCell(6, 1, 1, 1)), BadCellError, ["R1", "m=6", "1..5"]),
        (TagRead("R2", 0.0, CarpetCell(1, 1, 1, 0)), BadCellError, ["R2", "y=0", "1..11"]),
        (TagRead("R1", 0.0, CarpetCell(1, 1, 1, 1, carpet="hall")), BadCellError, ["R1", "hall"]),
        (TagRead("R7", 0.0, CarpetCell(1, 1, 1, 1)), UnknownReaderError, ["R7", "R1, R2, R3, R4"]),
        (TagRead("R1", 0.0, uid="E0040100DEADBEEF"), UnknownTagError, ["R1", "E0040100DEADBEEF"]),
        (TagRead("R1", 0.0), BadReadError, ["R1", "neither"]),
    ],
)
def test_bad_reads_raise_a_clear_error(read: TagRead, error: type, words: list[str]) -> None:
    with pytest.raises(error) as info:
        estimate(STAND, CARPET, [read], tag_map={})
    assert isinstance(info.value, EstimationError)
    for word in words:
        assert word in str(info.value)


def test_bad_cell_is_also_a_geometry_error() -> None:
    with pytest.raises(GeometryError):
        estimate(STAND, CARPET, [TagRead("R1", 0.0, CarpetCell(1, 9, 1, 1))])


def test_duplicate_reader_is_rejected() -> None:
    with pytest.raises(DuplicateReadError, match="R1"):
        estimate(STAND, CARPET, reads_of([WORKED[0], WORKED[0]]))


def test_lenient_mode_drops_bad_reads_and_flags_them() -> None:
    reads, _ = noiseless_reads(150.0, 90.0, 0.0)
    bad = TagRead("R3", 0.0, CarpetCell(9, 1, 1, 1))
    pose = estimate(STAND, CARPET, [reads[0], reads[1], bad, reads[3]], strict=False)
    assert pose is not None
    assert pose.readers == ("R1", "R2", "R4")
    assert "bad-read:R3" in pose.quality
    result = solve(STAND, CARPET, [bad], strict=False)
    assert isinstance(result, NoFix) and result.flags == ("bad-read:R3",)


def test_uid_reads_resolve_through_the_tag_map() -> None:
    tag_map = {f"UID{i}": CarpetCell(*cell) for i, (_, cell) in enumerate(WORKED)}
    reads = [TagRead(reader=r, time=1.0, uid=f"uid{i}") for i, (r, _) in enumerate(WORKED)]
    by_uid = estimate(STAND, CARPET, reads, estimator="paper", tag_map=tag_map)
    by_cell = estimate(STAND, CARPET, reads_of(WORKED, time=1.0), estimator="paper")
    assert by_uid == by_cell


def test_paper_estimator_needs_corner_readers() -> None:
    readers = (ReaderConfig(id="A", offset=(10.0, 0.0)), ReaderConfig(id="B", offset=(-10.0, 5.0)))
    odd = ObjectConfig(id="odd", a=30.0, b=30.0, readers=readers)
    with pytest.raises(LayoutError, match="on an axis"):
        estimate(odd, CARPET, [TagRead("A", 0.0, CarpetCell(1, 1, 1, 1))], estimator="paper")
    assert estimate(odd, CARPET, [TagRead("A", 0.0, CarpetCell(1, 1, 1, 1))], estimator="rigid") is not None


def test_unknown_estimator_is_a_protocol_error() -> None:
    for call in (
        lambda: estimate(STAND, CARPET, reads_of(WORKED), estimator="kalman"),
        lambda: estimate_batch(STAND, CARPET, np.zeros((1, 4, 2)), np.ones((1, 4), dtype=bool), estimator="kalman"),
    ):
        with pytest.raises(UnknownEstimatorError, match=r"estimator 'kalman' \(known: rigid, paper\)") as caught:
            call()
        assert isinstance(caught.value, EstimationError) and isinstance(caught.value, ValueError)
