"""What the page draws for what an object says: lost and lifted objects, terminals and their estimates.

The web agent runs in this process on a real router; the test itself speaks for the objects (their
liveliness tokens, their poses and events, a terminal's estimate), as their agents would.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from roomsense.agents.runtime import load_deployment, put_message, stamp
from roomsense.agents.web.agent import WebAgent
from roomsense.protocol import messages as m
from roomsense.protocol.building import single_room_building

from ...support.network import loopback_config
from .conftest import ROOT, Running, open_page


def pose(session: zenoh.Session, object_id: str, x: float, y: float, seq: int) -> m.Pose:
    now, hlc, _ = stamp(session)
    return m.Pose(
        object=object_id, seq=seq, time=now, x=x, y=y, heading=45.0, sigma_xy=3.0, sigma_heading=2.0,
        readers=("R1",), estimator="rigid", hlc=hlc,
    )  # fmt: skip


def element(page: Any, object_id: str) -> dict[str, Any]:
    return page.evaluate(
        "(id) => { const e = document.querySelector(`g.object[data-object='${id}']`);"
        " return e ? {...e.dataset, classes: e.getAttribute('class'), display: e.getAttribute('display')} : null; }",
        object_id,
    )


def test_a_lost_object_and_a_lifted_one_are_drawn_so(web: Running, browser: Any, page_errors: list[str]) -> None:
    session = web.session
    token = session.liveliness().declare_token("lab/web/agents/object/cart")
    try:
        page = open_page(browser, web.agent.url, page_errors)
        page.wait_for_selector("#views")
        put_message(session, "lab/web/objects/cart/pose", pose(session, "cart", 120.0, 80.0, 1))
        page.wait_for_function("() => document.querySelector(\"g.object[data-object='cart'][data-x='120.00']\")")
        cart = element(page, "cart")
        assert cart["y"] == "80.00" and cart["heading"] == "45.0" and "lost" not in cart["classes"]
        assert page.get_attribute("g.object[data-object='cart'] .sigma", "r") == "3.00"
        put_message(session, "lab/web/objects/cart/events", m.ObjectLifted(object="cart", seq=2, time=time.time()))
        page.wait_for_function(
            "() => document.querySelector(\"g.object[data-object='cart']\").classList.contains('lifted')"
        )
        assert "cart lifted" in (page.text_content("#feed") or "")
    finally:
        token.undeclare()
    page.wait_for_function("() => document.querySelector(\"g.object[data-object='cart']\").classList.contains('lost')")
    assert not page_errors


@pytest.fixture
def tag_grid(zenoh_endpoint: str) -> Iterator[Running]:
    deployment = load_deployment(ROOT / "deployments" / "tag-grid")
    stop = threading.Event()
    with zenoh.open(loopback_config("client", connect=[zenoh_endpoint])) as session:
        agent = WebAgent(deployment, single_room_building(deployment), single=True, port=0)
        agent.start(session)
        thread = threading.Thread(target=agent.run, args=(stop,), daemon=True)
        thread.start()
        try:
            yield Running(agent, session)
        finally:
            stop.set()
            thread.join(10)
            agent.close()


def test_terminals_show_at_their_estimates(tag_grid: Running, browser: Any, page_errors: list[str]) -> None:
    session = tag_grid.session
    page = open_page(browser, tag_grid.agent.url + "#terminals", page_errors)
    page.wait_for_selector("#terminal-table tr[data-terminal='phone-1']")
    assert page.locator(".grid .grid-tag").count() == 13 * 9  # 12 m x 8 m, a tag every metre
    now, hlc, _ = stamp(session)
    estimate = m.LocationEstimate(
        terminal="phone-1", seq=7, time=now, x=512.5, y=301.0, algorithm="wa", tags_used=("g4-6", "g4-7", "g5-6"),
        error_estimate=35.0, hlc=hlc,
    )  # fmt: skip
    put_message(session, "lab/tag-grid/location/phone-1/estimate", estimate)
    put_message(session, "lab/tag-grid/objects/phone-1/pose", pose(session, "phone-1", 512.5, 301.0, 8))
    page.wait_for_function(
        "() => document.querySelector(\"#terminal-table tr[data-terminal='phone-1']\").textContent.includes('512.5')"
    )
    cells = page.evaluate(
        "() => [...document.querySelectorAll(\"#terminal-table tr[data-terminal='phone-1'] td\")]"
        ".map((e) => e.textContent)"
    )
    assert cells[:7] == ["phone-1", "tag-grid", "wa", "512.5", "301.0", "35.0", "3"]
    page.wait_for_function("() => document.querySelector(\"g.object[data-object='phone-1'][data-x='512.50']\")")
    assert not page_errors
