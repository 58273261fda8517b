"""Path loss (eq. 1-3), Aloha reading time (eq. 10) and the MLT terms (eq. 16-17) against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roomsense.protocol.location.pathloss import PathLossModel
from roomsense.protocol.location.timing import (
    AlohaParams,
    WlanParams,
    estimate_transfer_time,
    localization_time,
    tag_reading_time,
    taglist_transfer_time,
)

MODEL = PathLossModel()  # Pt 30 dBm, PL0 70 dB at 1 m, N = 3.6


def test_rss_follows_the_log_distance_model() -> None:
    assert float(MODEL.rss(1.0)) == pytest.approx(-40.0)
    assert float(MODEL.rss(10.0)) == pytest.approx(-76.0)  # 30 - 70 - 36
    assert float(MODEL.rss(2.0, fading_db=3.0)) == pytest.approx(-40.0 - 36 * math.log10(2.0) - 3.0)


def test_distance_inverts_rss_and_clamps_the_near_field() -> None:
    d = np.array([0.1, 0.5, 1.0, 3.0, 7.5])
    assert MODEL.distance(MODEL.rss(d)) == pytest.approx(d)
    assert float(MODEL.rss(0.01)) == float(MODEL.rss(0.1))
    assert float(MODEL.distance(0.0)) == pytest.approx(0.1)


def test_threshold_gives_back_the_read_range() -> None:
    threshold = MODEL.threshold_for_range(5.0)
    assert threshold == pytest.approx(-40.0 - 36 * math.log10(5.0))
    assert float(MODEL.distance(threshold)) == pytest.approx(5.0)


def test_fading_stretches_the_apparent_distance() -> None:
    assert float(MODEL.range_factor(36.0)) == pytest.approx(10.0)
    assert float(MODEL.range_factor(0.0)) == 1.0


def test_aloha_reading_time_hand_computed() -> None:
    # n = 10 tags, lambda = 30/s, K = 5 (a = 3 slots), s = 96/106 kb/s = 0.90566 ms
    # G = n lambda s = 0.271698; slotted: e^G = 1.312191, pure: e^2G = 1.721845
    # T = n s (1 + (e^xG - 1) a) + 1/lambda
    assert float(tag_reading_time(10, "slotted")) == pytest.approx(0.0508721, rel=1e-5)
    assert float(tag_reading_time(10, "pure")) == pytest.approx(0.0620023, rel=1e-5)
    # one tag: G = 0.0271698; slotted e^G - 1 = 0.0275423 -> s (1 + 0.082627) + 1/30
    assert float(tag_reading_time(1, "slotted")) == pytest.approx(96 / 106e3 * 1.0826269 + 1 / 30, rel=1e-5)


def test_aloha_reading_time_grows_with_tags_and_slotted_beats_pure() -> None:
    tags = np.array([1, 5, 20, 80])
    slotted = tag_reading_time(tags, "slotted")
    pure = tag_reading_time(tags, "pure")
    assert (np.diff(slotted) > 0).all()
    assert (slotted < pure).all()
    assert float(tag_reading_time(0, "pure")) == 0.0
    faster = tag_reading_time(10, "slotted", AlohaParams(slot_s=0.45e-3))
    assert float(faster) < float(slotted[1] * 2)


def test_unknown_aloha_variant_is_an_error() -> None:
    with pytest.raises(ValueError, match="pure, slotted"):
        tag_reading_time(3, "framed")  # type: ignore[arg-type]


def test_wlan_terms_of_the_localization_time() -> None:
    wlan = WlanParams()
    assert wlan.collision_delay_s == pytest.approx(9.92e-3)  # (1023 - 31) / 2 * 20 us
    assert float(taglist_transfer_time(10)) == pytest.approx(480e-6 + 9.92e-3 + 1e-6)  # 48 us per tag
    assert estimate_transfer_time() == pytest.approx(160 / 2e6 + 9.92e-3 + 1e-6)
    total = localization_time(10, 1e6, variant="slotted", flops_per_s=1e9)
    expected = 0.0508721 + (480e-6 + 9.92e-3 + 1e-6) + 1e-3 + (80e-6 + 9.92e-3 + 1e-6)
    assert float(total) == pytest.approx(expected, rel=1e-5)
