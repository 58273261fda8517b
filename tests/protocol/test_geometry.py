"""Carpet geometry: eq. (1)-(2), the carpet→room frame, cell validation, nearest tags, quantization."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roomsense.protocol.deployment import Carpet
from roomsense.protocol.errors import GeometryError
from roomsense.protocol.geometry import (
    CarpetFrame,
    CellOutOfRange,
    cell_centre,
    check_cell,
    nearest_tag,
    quantization,
    tag_centre,
    tag_centres,
    tag_table,
)
from roomsense.protocol.messages import CarpetCell

from .conftest import CARPET

# The paper's worked example (section IV.E): readings and the tag centres it computes.
WORKED = {
    "R1": ((2, 1, 2, 11), (72.75, 57.75)),
    "R2": ((2, 1, 2, 3), (72.75, 13.75)),
    "R3": ((1, 1, 2, 2), (12.75, 8.25)),
    "R4": ((1, 2, 2, 1), (12.75, 62.75)),
}


def rotated(origin: tuple[float, float], axis: tuple[float, float]) -> Carpet:
    return msgspec.structs.replace(CARPET, origin=origin, axis=axis)


@pytest.mark.parametrize("reader", sorted(WORKED))
def test_worked_example_tag_centres(reader: str) -> None:
    cell, expected = WORKED[reader]
    assert tag_centre(CARPET, *cell) == expected


def test_vectorized_centres_equal_scalar() -> None:
    cells = np.array([cell for cell, _ in WORKED.values()])
    centres = tag_centres(CARPET, cells[:, 0], cells[:, 1], cells[:, 2], cells[:, 3])
    assert centres.tolist() == [list(expected) for _, expected in WORKED.values()]


@pytest.mark.parametrize(
    ("cell", "field", "value", "high"),
    [
        ((0, 1, 1, 1), "m", 0, 5),
        ((6, 1, 1, 1), "m", 6, 5),
        ((1, 4, 1, 1), "n", 4, 3),
        ((1, 1, 8, 1), "x", 8, 7),
        ((1, 1, 1, 12), "y", 12, 11),
        ((1, 1, 1, -3), "y", -3, 11),
    ],
)
def test_out_of_range_cell_names_value_and_range(cell, field: str, value: int, high: int) -> None:
    with pytest.raises(CellOutOfRange) as info:
        check_cell(CARPET, *cell)
    error = info.value
    assert isinstance(error, GeometryError)
    assert (error.field, error.value, error.low, error.high, error.carpet) == (field, value, 1, high, "main")
    assert f"{field}={value} is outside 1..{high}" in str(error)


def test_untagged_cell_is_accepted_and_reported() -> None:
    assert check_cell(CARPET, 1, 1, 2, 2) is True  # (2 + 2) even: tagged at parity 0
    assert check_cell(CARPET, 2, 1, 2, 11) is False  # the paper's R1 read lies on an untagged cell


def test_checkerboard_has_39_tags_per_pad() -> None:
    table = tag_table(CARPET)
    assert len(table) == 39 * CARPET.pads_m * CARPET.pads_n
    assert all(check_cell(CARPET, *map(int, cell)) for cell in table.cells)


@settings(max_examples=60, deadline=None)
@given(
    ox=st.floats(-500, 500),
    oy=st.floats(-500, 500),
    angle=st.floats(0, 360),
    px=st.floats(0, 300),
    py=st.floats(0, 180),
    heading=st.floats(0, 359.9),
)
def test_frame_round_trip(ox: float, oy: float, angle: float, px: float, py: float, heading: float) -> None:
    axis = (math.cos(math.radians(angle)) * 3, math.sin(math.radians(angle)) * 3)  # not unit on purpose
    frame = CarpetFrame.of(rotated((ox, oy), axis))
    x, y = frame.to_room(px, py)
    back = frame.to_carpet(x, y)
    assert back == pytest.approx((px, py), abs=1e-9)
    assert math.dist((x, y), (ox, oy)) == pytest.approx(math.hypot(px, py), abs=1e-9)
    turned = frame.heading_to_carpet(frame.heading_to_room(heading))
    assert min(abs(turned - heading), 360 - abs(turned - heading)) < 1e-9
    array = frame.points_to_carpet(frame.points_to_room(np.array([[px, py]])))
    assert array[0].tolist() == pytest.approx([px, py], abs=1e-9)


def test_carpet_axis_maps_m_direction_into_the_room() -> None:
    carpet = rotated((100.0, 50.0), (0.0, 1.0))  # the carpet's x axis points along room +y
    frame = CarpetFrame.of(carpet)
    assert frame.to_room(10.0, 0.0) == pytest.approx((100.0, 60.0))
    assert frame.to_room(0.0, 10.0) == pytest.approx((90.0, 50.0))  # carpet y is axis turned +90°
    assert frame.heading_to_room(0.0) == pytest.approx(90.0)
    assert cell_centre(carpet, CarpetCell(1, 1, 1, 1)) == pytest.approx((100 - 2.75, 50 + 4.25))


def test_nearest_tag_of_a_tag_centre_is_that_tag() -> None:
    cell, distance = nearest_tag(CARPET, 12.75, 8.25)
    assert (cell.m, cell.n, cell.x, cell.y, cell.carpet) == (1, 1, 2, 2, "main")
    assert distance == 0.0


def test_nearest_tag_over_an_untagged_cell_is_a_neighbour() -> None:
    # Cell (2, 3) of pad (1, 1) is untagged; its four neighbours are tagged.
    px, py = tag_centre(CARPET, 1, 1, 2, 3)
    cell, distance = nearest_tag(CARPET, px + 0.5, py)
    assert (cell.x, cell.y) in {(3, 3), (2, 2), (2, 4)}
    assert check_cell(CARPET, cell.m, cell.n, cell.x, cell.y)
    assert 0 < distance <= CARPET.tag_width


def test_quantization_bound_is_the_covering_radius_inside_a_pad() -> None:
    q = quantization(CARPET)
    assert q.bound == pytest.approx((8.5**2 + 5.5**2) / (2 * 8.5))
    assert q.sigma == pytest.approx(math.sqrt(2 * 8.5 * 5.5 / 12))
    # Brute force over one lattice period inside pad (2, 2), on a 0.1 cm grid.
    table = tag_table(CARPET)
    xs, ys = np.meshgrid(np.linspace(72, 89, 171), np.linspace(70, 81, 111))
    points = np.stack([xs.ravel(), ys.ravel()], axis=1)
    near = table.carpet_xy[(np.abs(table.carpet_xy - 80).max(axis=1) < 25)]
    d = np.sqrt(((points[:, None, :] - near[None]) ** 2).sum(axis=2)).min(axis=1)
    assert d.max() <= q.bound + 1e-9
    assert d.max() >= q.bound - 0.1
