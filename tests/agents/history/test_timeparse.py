"""Times and ranges in history queries: Zenoh's ``_time`` syntax, RFC 3339, durations."""

from __future__ import annotations

from datetime import UTC, datetime

import pytest

from roomsense.agents.history.errors import HistoryQueryError, TimeSyntaxError
from roomsense.agents.history.timeparse import (
    EPSILON,
    TimeRange,
    parse_duration,
    parse_instant,
    parse_time_range,
    range_from_params,
)
from roomsense.agents.runtime import QueryRefused, query_params

NOW = 1_765_569_600.0  # 2025-12-12T20:00:00Z


@pytest.mark.parametrize(
    ("text", "seconds"),
    [
        ("10s", 10.0),
        ("-30m", -1800.0),
        ("1h", 3600.0),
        ("-1h", -3600.0),
        ("2d", 172800.0),
        ("500ms", 0.5),
        ("1w", 604800.0),
        ("250u", 0.00025),
        ("1.5h", 5400.0),
        ("7", 7.0),
    ],
)
def test_durations(text: str, seconds: float) -> None:
    assert parse_duration(text) == pytest.approx(seconds)


def test_instants() -> None:
    assert parse_instant("now()", NOW) == NOW
    assert parse_instant("now(-1h)", NOW) == NOW - 3600
    assert parse_instant("now(-30m)", NOW) == NOW - 1800
    assert parse_instant("now(-10s)", NOW) == NOW - 10
    assert parse_instant("now(5m)", NOW) == NOW + 300
    assert parse_instant("1765569600.5", NOW) == 1765569600.5
    assert parse_instant("2025-12-12T20:00:00Z", NOW) == NOW
    assert parse_instant("2025-12-12T21:00:00+01:00", NOW) == NOW
    assert parse_instant("2025-12-12T20:00:00.250Z", NOW) == NOW + 0.25
    assert parse_instant("2025-12-12T20:00:00", NOW) == datetime(2025, 12, 12, 20, tzinfo=UTC).timestamp()


@pytest.mark.parametrize("bad", ["", "yesterday", "now(-1x)", "now(", "2025-13-01T00:00:00Z", "nan", "inf"])
def test_bad_instants_name_the_text(bad: str) -> None:
    with pytest.raises(TimeSyntaxError) as caught:
        parse_instant(bad, NOW)
    assert bad in str(caught.value) or bad == ""


def test_zenoh_time_ranges() -> None:
    assert parse_time_range("[now(-1h)..]", NOW) == TimeRange(NOW - 3600, None)
    assert parse_time_range("[now(-1h)..now()]", NOW) == TimeRange(NOW - 3600, NOW)
    assert parse_time_range("[..now(-10s)]", NOW) == TimeRange(None, NOW - 10)
    assert parse_time_range("[2025-12-12T19:00:00Z..2025-12-12T20:00:00Z]", NOW) == TimeRange(NOW - 3600, NOW)
    assert parse_time_range("[now(-30m);10m]", NOW) == TimeRange(NOW - 1800, NOW - 1200)
    exclusive = parse_time_range("]100..200[", NOW)
    assert exclusive.start == pytest.approx(100 + EPSILON) and exclusive.end == pytest.approx(200 - EPSILON)
    assert parse_time_range("[..]", NOW) == TimeRange(None, None)


@pytest.mark.parametrize("bad", ["now(-1h)..", "[now(-1h)]", "[200..100]", "(1..2)", "[a..b]"])
def test_bad_ranges(bad: str) -> None:
    with pytest.raises(TimeSyntaxError, match=r"_time|not a time|ends before"):
        parse_time_range(bad, NOW)


def test_params_prefer_time_selector_then_from_to() -> None:
    assert range_from_params({"_time": "[now(-1h)..]", "from": "0"}, NOW) == TimeRange(NOW - 3600, None)
    assert range_from_params({"from": "100", "to": "2025-12-12T20:00:00Z"}, NOW) == TimeRange(100.0, NOW)
    assert range_from_params({}, NOW, default=TimeRange(1.0, 2.0)) == TimeRange(1.0, 2.0)
    with pytest.raises(TimeSyntaxError, match="before"):
        range_from_params({"from": "200", "to": "100"}, NOW)


def test_selector_parameters_reach_the_parser_intact() -> None:
    params = query_params("lab/r/history/objects/a/trajectory?_time=[now(-1h)..now(-10s)];format=columns")
    assert params == {"_time": "[now(-1h)..now(-10s)]", "format": "columns"}
    assert parse_time_range(params["_time"], NOW) == TimeRange(NOW - 3600, NOW - 10)
    assert query_params("k?from=1&to=2") == {"from": "1", "to": "2"}


def test_a_bad_time_is_a_refused_query() -> None:
    with pytest.raises(TimeSyntaxError) as caught:
        parse_instant("soon", NOW)
    assert isinstance(caught.value, HistoryQueryError) and isinstance(caught.value, QueryRefused)
