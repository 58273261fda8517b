"""A reader whose device never comes: said at once, and said again while it is retried, never only at debug."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from roomsense.agents.object.readers import open_readers
from roomsense.protocol.deployment import parse_deployment

from ...support.rooms import cart_room
from ...support.waiting import eventually


def test_a_reader_that_stays_down_is_reported_while_it_is_retried(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    deployment = parse_deployment(
        cart_room('{ route = "static", waypoints = [[120.0, 90.0, 0.0]] }', reopen_min_s=0.02, reopen_max_s=0.05)
    )
    absent = tmp_path / "ttyUSB7"
    caplog.set_level(logging.WARNING, logger="roomsense.agents.object.pool")
    pool = open_readers(deployment, deployment.object("cart"), {"R1": f"rdm6300://{absent}"})
    try:
        assert "R1" in pool.opened_down and str(absent) in pool.opened_down["R1"]
        pool.report_every_s = 0.2

        def said_again() -> list[str]:
            return [r.getMessage() for r in caplog.records if "R1 still cannot be opened" in r.getMessage()]

        assert eventually(lambda: len(said_again()) >= 2, timeout=10), caplog.text
        again = said_again()
        assert str(absent) in again[0] and "tries in" in again[0] and "trying again every" in again[0]
    finally:
        pool.close()
