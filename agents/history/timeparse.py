"""Times in history queries: Unix seconds, RFC 3339 / ISO 8601, ``now(±duration)`` and Zenoh ``_time`` ranges.

Zenoh's time-range syntax (the ``_time`` selector parameter) is
``[a..b]``, ``[a..]``, ``[..b]`` with ``]`` / ``[`` flipped for exclusive
bounds, or ``[a;duration]`` for a span from ``a``. Each bound is ``now()``,
``now(-1h)`` (units ``u``/``us``, ``ms``, ``s``, ``m``, ``h``, ``d``, ``w``),
an RFC 3339 instant, or plain Unix seconds. Exclusive bounds are honoured by
moving the bound one microsecond inwards.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from datetime import UTC, datetime

from .errors import TimeSyntaxError

_UNITS = {"u": 1e-6, "us": 1e-6, "ms": 1e-3, "s": 1.0, "m": 60.0, "h": 3600.0, "d": 86400.0, "w": 604800.0}
_DURATION = re.compile(r"^\s*([+-]?(?:\d+(?:\.\d*)?|\.\d+))\s*(us|u|ms|s|m|h|d|w)?\s*$")
_NOW = re.compile(r"^now\(\s*([^)]*)\)$")
EPSILON = 1e-6


def parse_duration(text: str) -> float:
    """``'-1h'`` → -3600.0; a bare number is seconds."""
    match = _DURATION.match(text)
    if not match:
        raise TimeSyntaxError(f"{text!r} is not a duration (like 10s, -30m, 1h, 2d, 500ms)")
    return float(match.group(1)) * _UNITS[match.group(2) or "s"]


def parse_instant(text: str, now: float) -> float:
    """One instant as Unix seconds: ``now()``, ``now(-1h)``, RFC 3339 / ISO 8601, or a number of seconds."""
    value = text.strip()
    if not value:
        raise TimeSyntaxError("empty time")
    match = _NOW.match(value)
    if match:
        offset = match.group(1).strip()
        try:
            return now + (parse_duration(offset) if offset else 0.0)
        except TimeSyntaxError as exc:
            raise TimeSyntaxError(f"time {text!r}: {exc}") from None
    try:
        seconds = float(value)
    except ValueError:
        seconds = None
    if seconds is not None:
        if not math.isfinite(seconds):
            raise TimeSyntaxError(f"time {text!r} is not finite")
        return seconds
    iso = value[:-1] + "+00:00" if value.endswith(("Z", "z")) else value
    try:
        instant = datetime.fromisoformat(iso)
    except ValueError:
        raise TimeSyntaxError(
            f"{text!r} is not a time (Unix seconds, RFC 3339 like 2026-12-12T20:00:00Z, now() or now(-1h))"
        ) from None
    if instant.tzinfo is None:
        instant = instant.replace(tzinfo=UTC)
    return instant.timestamp()


@dataclass(frozen=True)
class TimeRange:
    """A closed range of Unix seconds; ``None`` is unbounded on that side."""

    start: float | None = None
    end: float | None = None

    def bounds(self) -> tuple[float, float]:
        return (-math.inf if self.start is None else self.start, math.inf if self.end is None else self.end)

    def contains(self, t: float) -> bool:
        lo, hi = self.bounds()
        return lo <= t <= hi


def parse_time_range(text: str, now: float) -> TimeRange:
    """Zenoh's ``_time`` value: ``[now(-1h)..]``, ``[a..b]``, ``]a..b[``, ``[a;1h]``."""
    value = text.strip()
    if len(value) < 2 or value[0] not in "[]" or value[-1] not in "[]":
        raise TimeSyntaxError(f"_time={text!r} must look like [a..b], [a..], [..b] or [a;duration]")
    start_exclusive = value[0] == "]"
    end_exclusive = value[-1] == "["
    body = value[1:-1]
    if ".." in body:
        start_text, _, end_text = body.partition("..")
        start = parse_instant(start_text, now) if start_text.strip() else None
        end = parse_instant(end_text, now) if end_text.strip() else None
    elif ";" in body:
        start_text, _, span_text = body.partition(";")
        start = parse_instant(start_text, now)
        end = start + parse_duration(span_text)
    else:
        raise TimeSyntaxError(f"_time={text!r} has neither '..' nor ';' between its bounds")
    if start is not None and start_exclusive:
        start += EPSILON
    if end is not None and end_exclusive:
        end -= EPSILON
    if start is not None and end is not None and end < start:
        raise TimeSyntaxError(f"_time={text!r} ends before it starts")
    return TimeRange(start, end)


def range_from_params(params: dict[str, str], now: float, *, default: TimeRange | None = None) -> TimeRange:
    """The time range of a query: ``_time`` wins, else ``from``/``to``; ``default`` when neither is given."""
    if "_time" in params:
        return parse_time_range(params["_time"], now)
    start_text, end_text = params.get("from"), params.get("to")
    if start_text is None and end_text is None:
        return default if default is not None else TimeRange()
    start = parse_instant(start_text, now) if start_text else None
    end = parse_instant(end_text, now) if end_text else None
    if start is not None and end is not None and end < start:
        raise TimeSyntaxError(f"to={end_text!r} is before from={start_text!r}")
    return TimeRange(start, end)
