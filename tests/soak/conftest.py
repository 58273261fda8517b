"""The soak is left out of the ordinary run (``make test``): it runs when asked for with ``-m soak``.

``.ci/run`` runs it as ``make soak``: 60 s of faults after the room is up (``ROOMSENSE_SOAK_S`` sets another
length, e.g. 600 for a long one).
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if "soak" in (config.getoption("markexpr") or ""):
        return
    soaks = [item for item in items if item.get_closest_marker("soak") is not None]
    if soaks:
        config.hook.pytest_deselected(items=soaks)
        items[:] = [item for item in items if item.get_closest_marker("soak") is None]
