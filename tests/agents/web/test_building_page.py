"""A building's page: every room side by side or one at a time, and a room with no agent is said to be stopped."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from roomsense.agents.runtime.deployment import load_building
from roomsense.agents.web.agent import WebAgent

from ...support.network import loopback_config
from .conftest import open_page

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture
def building_page(zenoh_endpoint: str) -> Iterator[str]:
    """The web agent of ``deployments/building`` on a router of its own, no room running."""
    building = load_building(ROOT / "deployments" / "building")
    stop = threading.Event()
    with zenoh.open(loopback_config("client", connect=[zenoh_endpoint])) as session:
        agent = WebAgent(building.site_view(), building, single=False, port=0)
        agent.start(session)
        thread = threading.Thread(target=agent.run, args=(stop,), daemon=True)
        thread.start()
        try:
            yield agent.url
        finally:
            stop.set()
            thread.join(10)
            agent.close()


def test_rooms_side_by_side_and_one_at_a_time(building_page: str, browser: Any, page_errors: list[str]) -> None:
    page = open_page(browser, building_page, page_errors)
    page.wait_for_selector(".room[data-room='tag-grid']")
    assert page.text_content("#title") == "roomsense · lab: 3 rooms"
    shown = page.evaluate(
        "() => [...document.querySelectorAll('.room')].filter((e) => !e.hidden).map((e) => e.dataset.room)"
    )
    assert shown == ["smart-room", "playground", "tag-grid"]
    assert page.locator(".room[data-room='playground'] .tile").count() == 12
    assert page.locator(".room[data-room='smart-room'] .zone").count() == 3
    page.click("#rooms button[data-room='playground']")
    page.wait_for_function("() => location.hash === '#map/playground'")
    shown = page.evaluate(
        "() => [...document.querySelectorAll('.room')].filter((e) => !e.hidden).map((e) => e.dataset.room)"
    )
    assert shown == ["playground"]
    # nothing of the rooms runs: the page must not look live
    page.wait_for_function("() => !document.getElementById('banner').hidden", timeout=10000)
    banner = page.text_content("#banner") or ""
    assert "no agent of smart-room, playground, tag-grid is running" in banner, banner
    assert not page_errors
