"""SA, WA, ML and NLS on hand-computed cases, and their batch forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roomsense.protocol.location.algorithms import (
    check_algorithm,
    flops,
    multilateration,
    multilateration_batch,
    nonlinear,
    simple_average,
    simple_average_batch,
    weighted_average,
    weighted_average_batch,
)
from roomsense.protocol.location.errors import UnknownAlgorithmError

SQUARE = [(0.0, 0.0), (2.0, 0.0), (0.0, 2.0), (2.0, 2.0)]


def ranges_to(point: tuple[float, float], tags: list[tuple[float, float]]) -> list[float]:
    return [math.hypot(point[0] - x, point[1] - y) for x, y in tags]


def test_simple_average_is_the_mean_of_the_tags() -> None:
    assert simple_average(SQUARE) == pytest.approx((1.0, 1.0))
    assert simple_average([(0.0, 0.0), (2.0, 0.0), (0.0, 4.0)]) == pytest.approx((2 / 3, 4 / 3))


def test_weighted_average_weights_by_inverse_rss_magnitude() -> None:
    # w = 1/10 and 1/30: x = (0 * 0.1 + 4 / 30) / (0.1 + 1 / 30) = 1.0
    assert weighted_average([(0.0, 0.0), (4.0, 0.0)], [-10.0, -30.0]) == pytest.approx((1.0, 0.0))
    # equal RSS gives the simple average
    assert weighted_average(SQUARE, [-40.0] * 4) == pytest.approx((1.0, 1.0))


def test_weighted_average_stays_finite_at_zero_rss() -> None:
    x, y = weighted_average([(0.0, 0.0), (4.0, 0.0)], [0.0, -30.0])
    assert math.isfinite(x) and math.isfinite(y)
    assert x == pytest.approx(0.0, abs=1e-3)


def test_multilateration_hand_computed() -> None:
    tags = [(0.0, 0.0), (10.0, 0.0), (0.0, 10.0)]
    (x, y), fell_back = multilateration(tags, [5.0, math.sqrt(65.0), math.sqrt(45.0)])
    assert not fell_back
    assert (x, y) == pytest.approx((3.0, 4.0))


def test_multilateration_with_equal_ranges_on_a_square_gives_its_centre() -> None:
    # Each linearized row reads 2 dx x + 2 dy y = dx^2 + dy^2 (ranges cancel): the square's centre.
    (x, y), fell_back = multilateration(SQUARE, [5.0] * 4)
    assert not fell_back
    assert (x, y) == pytest.approx((1.0, 1.0))


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-500, 500), st.floats(-500, 500)), min_size=3, max_size=12, unique=True).filter(
        lambda pts: np.linalg.matrix_rank(np.asarray(pts) - np.asarray(pts)[0], tol=1.0) == 2
    ),
    st.tuples(st.floats(-400, 400), st.floats(-400, 400)),
)
def test_multilateration_is_exact_on_noiseless_ranges(
    tags: list[tuple[float, float]], truth: tuple[float, float]
) -> None:
    (x, y), fell_back = multilateration(tags, ranges_to(truth, tags))
    assert not fell_back
    assert x == pytest.approx(truth[0], abs=1e-5)
    assert y == pytest.approx(truth[1], abs=1e-5)


def test_multilateration_falls_back_to_wa_with_two_tags() -> None:
    tags = [(0.0, 0.0), (4.0, 0.0)]
    (x, y), fell_back = multilateration(tags, [1.0, 3.0], rss=[-10.0, -30.0])
    assert fell_back
    assert (x, y) == pytest.approx(weighted_average(tags, [-10.0, -30.0]))


def test_multilateration_falls_back_when_tags_are_collinear() -> None:
    tags = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, 0.0)]
    (x, y), fell_back = multilateration(tags, [1.0, 1.0, 1.0, 2.0], rss=[-40.0] * 4)
    assert fell_back
    assert (x, y) == pytest.approx((1.5, 0.0))


def test_nonlinear_refinement_converges_to_the_truth_from_afar() -> None:
    tags = [(0.0, 0.0), (300.0, 0.0), (0.0, 300.0), (300.0, 300.0), (150.0, 0.0)]
    truth = (110.0, 70.0)
    x, y = nonlinear(tags, ranges_to(truth, tags), (250.0, 250.0), min_distance=1.0, iterations=30)
    assert (x, y) == pytest.approx(truth, abs=1e-3)


def test_batch_rows_match_the_single_forms_and_empty_rows_are_nan() -> None:
    positions = np.array([SQUARE, [(0.0, 0.0), (4.0, 0.0), (9.0, 9.0), (9.0, 9.0)]], dtype=float)
    mask = np.array([[True] * 4, [True, True, False, False]])
    rss = np.array([[-40.0] * 4, [-10.0, -30.0, -1.0, -1.0]])
    assert simple_average_batch(positions, mask)[1] == pytest.approx((2.0, 0.0))
    assert weighted_average_batch(positions, rss, mask)[1] == pytest.approx((1.0, 0.0))
    empty = simple_average_batch(positions[:1], np.zeros((1, 4), dtype=bool))
    assert np.isnan(empty).all()
    ranges = np.array([ranges_to((0.5, 1.5), SQUARE), [1.0, 3.0, 0.0, 0.0]])
    estimates, fell_back = multilateration_batch(positions, ranges, mask, rss)
    assert estimates[0] == pytest.approx((0.5, 1.5))
    assert fell_back.tolist() == [False, True]
    assert estimates[1] == pytest.approx((1.0, 0.0))


def test_flop_counts_follow_the_paper_for_sa_and_wa_and_order_the_algorithms() -> None:
    assert float(flops("sa", 10)) == 22.0  # 2n additions + 2 divisions
    assert float(flops("wa", 10)) == 62.0  # 4n additions + 2n multiplications + 2 divisions
    assert float(flops("sa", 0)) == 0.0
    n = np.array([3, 10, 50])
    assert (flops("sa", n) < flops("wa", n)).all()
    assert (flops("wa", n) < flops("ml", n)).all()
    assert (flops("ml", n) < flops("nls", n)).all()


def test_unknown_algorithm_names_the_known_ones() -> None:
    assert check_algorithm("ml") == "ml"
    with pytest.raises(UnknownAlgorithmError, match="sa, wa, ml, nls"):
        check_algorithm("kalman")
