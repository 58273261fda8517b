"""The page in a real Chromium against a running ``roomsense up deployments/smart-room`` and ``roomsense web``.

Positions are read from the DOM (each object's ``data-object`` element carries ``data-x``, ``data-y`` and
``data-time``, the pose it was drawn from), and checked against what the room itself says: the poses on
the bus, the history store's ``where-at``. The last test stops the room.
"""

from __future__ import annotations

import signal
import threading
import time
from typing import Any

import pytest
import zenoh

from roomsense.agents.runtime import put_message
from roomsense.protocol import codec
from roomsense.protocol import messages as m

from ...support.waiting import eventually
from .conftest import Room, open_page

pytestmark = pytest.mark.slow

OBJECTS = ("stand", "tv", "board-1", "board-2")


class Poses:
    """Every pose the room publishes, by object and time, heard by a plain Zenoh subscriber of the test."""

    def __init__(self, session: zenoh.Session, prefix: str) -> None:
        self.by_time: dict[tuple[str, float], m.Pose] = {}
        self._lock = threading.Lock()
        self.subscriber = session.declare_subscriber(f"{prefix}/objects/*/pose", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        pose = codec.decode(sample.payload.to_bytes(), m.Pose)
        with self._lock:
            self.by_time[(pose.object, pose.time)] = pose

    def at(self, object_id: str, time_s: float) -> m.Pose | None:
        with self._lock:
            return self.by_time.get((object_id, time_s))


def drawn(page: Any) -> dict[str, dict[str, str]]:
    """Every drawn object's element attributes (``data-x``, ``data-y``, ``data-time``, ``data-zones``, …)."""
    return page.evaluate(
        """() => Object.fromEntries([...document.querySelectorAll('g.object[data-object]')]
             .filter((e) => e.getAttribute('display') !== 'none')
             .map((e) => [e.dataset.object, {...e.dataset, transform: e.getAttribute('transform'),
                                             classes: e.getAttribute('class')}]))"""
    )


def test_every_object_appears_at_its_place_within_two_seconds(
    smart_room: Room, browser: Any, page_errors: list[str]
) -> None:
    poses = Poses(smart_room.session, "lab/smart-room")
    try:
        page = open_page(browser, smart_room.url, page_errors)
        started = time.monotonic()
        page.wait_for_function(
            f"() => {list(OBJECTS)!r}.every((id) => {{"
            " const e = document.querySelector(`g.object[data-object='${id}']`);"
            " return e && e.dataset.x && e.getAttribute('display') !== 'none'; })",
            timeout=2000,
        )
        assert time.monotonic() - started < 2.0 + 0.5  # the wait above bounds it at 2 s
        # every element stands where a pose the room published put it: wait for a live pose of each
        assert eventually(lambda: all(poses.at(i, float(drawn(page)[i]["time"])) for i in OBJECTS), timeout=10), drawn(
            page
        )
        elements = drawn(page)
        for object_id in OBJECTS:
            element = elements[object_id]
            pose = poses.at(object_id, float(element["time"]))
            assert pose is not None
            assert float(element["x"]) == pytest.approx(pose.x, abs=0.01), object_id
            assert float(element["y"]) == pytest.approx(pose.y, abs=0.01), object_id
            assert element["transform"] == f"translate({_js(pose.x)},{_js(pose.y)})"
        title = page.text_content("#title")
        assert title == "roomsense · lab/smart-room"
        assert page.locator(".zone[data-zone='sunlit']").count() == 1
        assert page.locator(".carpet .tag").count() == 39 * 15  # the carpet paper's 3 x 5 pads of 39 tags
        assert not page_errors
    finally:
        poses.subscriber.undeclare()


def _js(value: float) -> str:
    """A number as JavaScript writes it in a template string."""
    return str(int(value)) if float(value).is_integer() else repr(value)


def test_an_element_moves_when_its_pose_changes(smart_room: Room, browser: Any, page_errors: list[str]) -> None:
    page = open_page(browser, smart_room.url, page_errors)
    page.wait_for_selector("g.object[data-object='stand'][data-x]")
    first = drawn(page)["stand"]
    moved: list[dict[str, str]] = []

    def has_moved() -> bool:
        now = drawn(page)["stand"]
        if (now["x"], now["y"]) != (first["x"], first["y"]):
            moved.append(now)
        return bool(moved)

    assert eventually(has_moved, timeout=15), "the stand follows the carpet paper's first route: its element must move"
    assert moved[0]["transform"] != first["transform"]
    assert not page_errors


def test_a_zone_entry_shows_in_the_feed(smart_room: Room, browser: Any, page_errors: list[str]) -> None:
    page = open_page(browser, smart_room.url, page_errors)
    page.wait_for_selector("#feed li[data-kind='zone-entered']", timeout=30000)
    text = page.text_content("#feed li[data-kind='zone-entered']") or ""
    assert " entered " in text, text
    # board-2 goes in and out of the sunlit zone every few seconds
    assert eventually(lambda: "board-2 entered sunlit" in (page.text_content("#feed") or ""), timeout=30)
    assert not page_errors


def test_untrusted_text_is_shown_as_text(smart_room: Room, browser: Any, page_errors: list[str]) -> None:
    page = open_page(browser, smart_room.url, page_errors)
    page.wait_for_selector("g.object[data-object='stand'][data-x]")
    hostile = '<img src=x onerror="window.pwned=1">'
    session = smart_room.session
    event = m.ZoneEntered(object="stand", seq=1, time=time.time(), zone=hostile)
    put_message(session, "lab/smart-room/context/events", event)
    page.wait_for_function("() => document.querySelector('#feed').textContent.includes('<img')", timeout=10000)
    assert page.evaluate("() => window.pwned === undefined")
    assert page.locator("#feed img").count() == 0


def test_the_slider_shows_an_earlier_position(smart_room: Room, browser: Any, page_errors: list[str]) -> None:
    page = open_page(browser, smart_room.url, page_errors)
    page.wait_for_selector("g.object[data-object='stand'][data-x]")
    span = smart_room.api("/api/span")
    assert span["first"] is not None, span
    earlier = span["first"] + 1.0
    answer = smart_room.api(f"/api/at?t={earlier}")["objects"]["stand"]
    assert answer["pose"] is not None, answer
    page.evaluate(
        "(t) => { const s = document.getElementById('slider'); s.value = String(t);"
        " s.dispatchEvent(new Event('input')); }",
        earlier,
    )
    page.wait_for_function("() => document.body.dataset.mode === 'past' && document.body.dataset.shown", timeout=10000)
    page.wait_for_function(
        "(t) => { const e = document.querySelector(\"g.object[data-object='stand']\");"
        " return e && Number(e.dataset.time) <= t + 1e-6 && e.classList.contains('past'); }",
        arg=float(page.evaluate("() => Number(document.getElementById('slider').value)")),
        timeout=10000,
    )
    shown = float(page.evaluate("() => Number(document.body.dataset.shown)"))
    stand = drawn(page)["stand"]
    answer = smart_room.api(f"/api/at?t={shown}")
    at = answer["objects"]["stand"]["pose"]
    assert all(event["time"] <= shown for event in answer["events"])
    assert float(stand["x"]) == pytest.approx(at["x"], abs=0.01) and float(stand["y"]) == pytest.approx(
        at["y"], abs=0.01
    )
    assert float(stand["time"]) <= shown
    page.wait_for_function("() => document.getElementById('connection').textContent === 'history'", timeout=5000)
    # one click and it is live again
    page.click("#live")
    page.wait_for_function("() => document.body.dataset.mode === 'live'")
    page.wait_for_function(
        "() => { const e = document.querySelector(\"g.object[data-object='stand']\");"
        " return e && !e.classList.contains('past') && Number(e.dataset.time) > Date.now() / 1000 - 5; }",
        timeout=10000,
    )
    assert not page_errors


def test_replay_plays_the_history_back(smart_room: Room, browser: Any, page_errors: list[str]) -> None:
    page = open_page(browser, smart_room.url, page_errors)
    page.wait_for_selector("g.object[data-object='stand'][data-x]")
    span = smart_room.api("/api/span")
    start = span["first"] + 0.5
    page.evaluate("(t) => window.roomsense.showAt(t)", start)
    page.wait_for_function("() => document.body.dataset.shown")
    page.click("button.speed[data-speed='10']")
    # while it plays at 10x, the stand is drawn where the history had it, later and later
    seen = page.wait_for_function(
        "(t) => { const e = document.querySelector(\"g.object[data-object='stand']\");"
        " const r = window.roomsense.state.replay;"
        " return r && r.speed === 10 && e.classList.contains('past') && Number(e.dataset.time) > t + 2"
        " && document.getElementById('clock').textContent; }",
        arg=start,
        timeout=15000,
    )
    assert "(10×)" in seen.json_value()
    # the feed tells what the context said then, as the replay passes it
    page.wait_for_function(
        "() => window.roomsense.state.replay && document.querySelectorAll('#feed-past li').length > 0"
        " && !document.getElementById('feed-past').hidden && document.getElementById('feed').hidden",
        timeout=30000,
    )
    assert (page.text_content("#feed-title") or "").startswith("Context events up to ")
    # it comes back to live by itself at the end of the history
    page.wait_for_function("() => document.body.dataset.mode === 'live'", timeout=60000)
    assert not page_errors


def test_clicking_an_object_shows_its_state_and_its_last_minutes(
    smart_room: Room, browser: Any, page_errors: list[str]
) -> None:
    page = open_page(browser, smart_room.url, page_errors)
    page.wait_for_selector("g.object[data-object='stand'][data-x]")
    page.dispatch_event("g.object[data-object='stand']", "click")  # objects may overlap: click this one
    page.wait_for_selector("#details:not([hidden])")
    assert page.text_content("#details-title") == "stand"
    assert page.text_content("#details dd[data-field='kind']") == "mobile-stand"
    assert page.text_content("#details dd[data-field='state']") == "live"
    page.wait_for_selector("polyline.trail[data-trail='stand']", timeout=10000)
    points = page.get_attribute("polyline.trail[data-trail='stand']", "points") or ""
    assert len(points.split()) > 5, points
    trajectory = smart_room.api("/api/trajectory?object=stand&seconds=300")
    assert trajectory["object"] == "stand" and trajectory["count"] > 5
    assert "poses over the last 5 minutes" in (page.text_content("#details-trail") or "")
    assert not page_errors


def test_the_stale_banner_appears_when_the_room_stops(smart_room: Room, browser: Any, page_errors: list[str]) -> None:
    page = open_page(browser, smart_room.url, page_errors)
    page.wait_for_selector("g.object[data-object='stand'][data-x]")
    page.wait_for_function("() => document.getElementById('banner').hidden", timeout=10000)
    smart_room.up.send_signal(signal.SIGTERM)
    smart_room.up.wait(60)
    page.wait_for_function("() => !document.getElementById('banner').hidden", timeout=15000)
    banner = page.text_content("#banner") or ""
    assert banner.startswith("Not live:"), banner
    assert page.evaluate("() => document.body.classList.contains('stale')")
    assert page.text_content("#connection") == "not live"
