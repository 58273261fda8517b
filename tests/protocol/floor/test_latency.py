"""The scan-latency model, eq. (1)-(10), against the paper's numbers."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from roomsense.protocol.floor.latency import LatencyError, LatencyModel, split_tiles

PAPER = LatencyModel(baud=38400, spi_bps=2e6, air_bps=2e6, w=13)


def test_terms_of_each_equation() -> None:
    assert PAPER.t_add == pytest.approx(10 / 38400 * 1e3)  # eq. 2
    assert PAPER.b_cont == 8 * 13 + 9  # eq. 3
    assert PAPER.t_cont == pytest.approx(113 / 2e6 * 1e3)
    assert PAPER.b_air == 8 * (1 + 5 + 13 + 1) + 9  # eq. 4
    assert PAPER.t_air == pytest.approx(169 / 2e6 * 1e3)
    assert PAPER.t_ack == PAPER.t_air
    assert PAPER.t_fwd == pytest.approx(104 / 2e6 * 1e3)  # eq. 5
    assert PAPER.t_write == pytest.approx(130 / 38400 * 1e3)  # eq. 6


def test_one_tile_and_scan_times_at_38400_baud() -> None:
    expected_one = 10 / 38400e-3 + 2 * (0.0565 + 0.0845 + 0.052 + 0.0845 + 0.26) + 130 / 38400e-3
    assert PAPER.t_scan_one_tile == pytest.approx(expected_one)  # eq. 7, ≈ 4.721 ms
    assert PAPER.t_scan(12) == pytest.approx(12 * expected_one)  # eq. 8
    assert PAPER.t_scan_one_tile_mod == pytest.approx(expected_one + 2.947)  # eq. 9
    assert PAPER.t_scan_mod(12) == pytest.approx(12 * (expected_one + 2.947))  # eq. 10


def test_twelve_tiles_fit_the_readers_decode_time() -> None:
    """The paper's claim: a 12-tile floor is scanned in less than T_reader = 100 ms on one master."""
    assert PAPER.t_scan_mod(12) < 100.0
    assert PAPER.t_scan_mod(12) == pytest.approx(92.014, abs=0.001)
    assert PAPER.masters_needed(12) == 1


def test_forty_eight_tiles_need_four_masters() -> None:
    assert PAPER.t_scan_mod(48) > 100.0
    assert PAPER.tiles_per_master() == 13
    assert PAPER.masters_needed(48) == 4
    runs = split_tiles(48, 4)
    assert PAPER.t_cycle_mod([len(r) for r in runs]) < 100.0


def test_slow_baud_rate_with_no_possible_plan_is_an_error() -> None:
    with pytest.raises(LatencyError, match="no number of masters"):
        LatencyModel(baud=1200).masters_needed(1)


@pytest.mark.parametrize("field", ["baud", "spi_bps", "air_bps", "t_reader_ms"])
def test_non_positive_rates_are_rejected(field: str) -> None:
    with pytest.raises(LatencyError, match=field):
        LatencyModel(**{field: 0.0})


@given(st.integers(1, 255), st.integers(1, 16))
def test_split_covers_every_tile_once(tiles: int, masters: int) -> None:
    masters = min(masters, tiles)
    runs = split_tiles(tiles, masters)
    flat = [t for run in runs for t in run]
    assert flat == list(range(1, tiles + 1))
    sizes = [len(r) for r in runs]
    assert max(sizes) - min(sizes) <= 1


@given(st.integers(1, 255), st.sampled_from([9600, 19200, 38400, 57600, 115200]))
def test_masters_needed_is_the_smallest_that_fits(tiles: int, baud: int) -> None:
    model = LatencyModel(baud=baud)
    masters = model.masters_needed(tiles)
    if masters <= tiles:
        fit = model.t_cycle_mod([len(r) for r in split_tiles(tiles, masters)])
        assert fit <= model.t_reader_ms + 1e-9
    if masters > 1:
        fewer = split_tiles(tiles, masters - 1)
        assert model.t_cycle_mod([len(r) for r in fewer]) > model.t_reader_ms
