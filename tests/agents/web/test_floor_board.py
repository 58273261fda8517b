"""The floor board is a view of the same page: the playground's tiles with the children's names, live and past."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest

from ...support.waiting import eventually
from .conftest import PLAYGROUND, Room, open_page, start_room

pytestmark = pytest.mark.slow

NAMES = {"Amira", "Omar", "Salma", "Youssef"}


@pytest.fixture(scope="module")
def playground(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Room]:
    room = start_room(PLAYGROUND, tmp_path_factory.mktemp("playground"))
    yield room
    room.close()


def board_names(page: Any, floor: str) -> set[str]:
    return set(
        page.evaluate(
            "(floor) => [...document.querySelectorAll(`.board[data-floor='${floor}'] .board-tile.occupied .who`)]"
            ".map((e) => e.textContent)",
            floor,
        )
    )


def test_the_board_shows_the_children_on_their_tiles_now_and_then(
    playground: Room, browser: Any, page_errors: list[str]
) -> None:
    page = open_page(browser, playground.url + "#floor", page_errors)
    page.wait_for_selector(".board[data-floor='playground'] .board-tile.occupied", timeout=20000)
    assert board_names(page, "playground") <= NAMES and board_names(page, "playground")
    summary = page.evaluate(
        "() => [...document.querySelectorAll(\".board[data-floor='playground'] tr[data-player] td:first-child\")]"
        ".map((e) => e.textContent)"
    )
    assert sorted(summary) == sorted(NAMES)
    assert page.is_visible("#view-floor") and not page.is_visible("#view-map")
    # who stood where a few seconds ago, from the history store's floor events
    moment = time.time() - 1.0
    past: list[dict[str, Any]] = []

    def stored() -> bool:  # a moment a second back in which the store already holds someone on the floor
        nonlocal moment
        moment = time.time() - 1.0
        past[:] = playground.api(f"/api/at?t={moment}")["tiles"].get("playground", [])
        return bool(past)

    assert eventually(stored, timeout=20), "the history store holds the playground's floor events"
    page.evaluate("(t) => window.roomsense.showAt(t)", moment)
    page.wait_for_function("(t) => Number(document.body.dataset.shown) === t", arg=moment)
    expected = {entry["player"].capitalize() for entry in past}
    assert eventually(lambda: board_names(page, "playground") == expected, timeout=5), (
        board_names(page, "playground"),
        past,
    )
    assert not page_errors
