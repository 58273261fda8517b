"""The garbage counter: counts per reason and key (the top keys only), logs each reason rate-limited."""

from __future__ import annotations

import logging

import pytest

from roomsense.agents.runtime import GarbageCounter


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_flood_is_logged_once_per_reason_every_few_seconds_with_the_count_since(
    caplog: pytest.LogCaptureFixture,
) -> None:
    clock = Clock()
    garbage = GarbageCounter(logging.getLogger("test.garbage"), "ctx", log_every_s=5.0, clock=clock)
    with caplog.at_level(logging.WARNING, logger="test.garbage"):
        for n in range(10_000):
            clock.now = 100.0 + n * 0.001  # ten seconds of bad samples
            garbage.count("lab/r/objects/x/pose", "spoofed", "from elsewhere")
        garbage.count("lab/r/objects/y/pose", "out of bounds", "(1e9, 0)")
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 3, lines  # spoofed at 100 s and at 105 s, out of bounds once
    assert lines[0] == "ctx: bad sample #1 on lab/r/objects/x/pose (spoofed) from elsewhere"
    assert lines[1].startswith("ctx: bad sample #5001 on lab/r/objects/x/pose (spoofed)")
    assert lines[1].endswith("[5000 more of this reason in 5 s]")
    assert garbage.by_reason == {"spoofed": 10_000, "out of bounds": 1} and garbage.total == 10_001
    assert garbage.last == ("lab/r/objects/y/pose", "out of bounds: (1e9, 0)")


def test_keys_are_counted_per_reason_and_only_the_top_ones_are_kept() -> None:
    garbage = GarbageCounter(logging.getLogger("test.garbage"), "ctx", top=3)
    for _ in range(600):
        garbage.count("k/loud", "spoofed")
    for n in range(1000):  # a scan over many keys, each seen once
        garbage.count(f"k/{n}", "spoofed")
    for _ in range(20):
        garbage.count("k/steady", "spoofed")
    top = garbage.top_keys("spoofed")
    # a key seen more often than one sample in ``top`` is always kept; counts of newcomers start high
    assert len(top) == 3 and top[0][0] == "k/loud" and top[0][1] >= 600
    assert "k/steady" in dict(top)  # a key that keeps coming rises into the kept ones
    assert garbage.snapshot() == {"spoofed": {"count": 1620, "keys": dict(top)}}
    assert garbage.top_keys("no such reason") == []
