"""The soak is left out of the ordinary run (``make test``): it runs when asked for with ``-m soak``.

``.ci/run`` runs it in its short form (``ROOMSENSE_SOAK_S=20 pytest tests/soak -m soak``), ``make soak``
in its full length (60 s of faults after the room is up).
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
