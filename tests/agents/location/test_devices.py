"""The simulated terminal's reader and the deployment's estimator, built from the tag-grid room."""

from __future__ import annotations

import numpy as np
import pytest

from roomsense.agents.location.devices import SimulatedTerminal
from roomsense.agents.location.errors import LocationAgentError
from roomsense.agents.location.repository import find_terminal, load_estimator
from roomsense.agents.runtime.devices import DeviceContext, ReaderSpecError, open_device
from roomsense.protocol.deployment import Deployment
from roomsense.protocol.location.readermodel import ReaderModel
from roomsense.protocol.messages import DetectedTag, TagList


def tag_grid_xy(tag: str) -> np.ndarray:
    """Where a tag ``g<row>-<column>`` of the tag-grid room lies (1 m apart from the origin), in cm."""
    row, column = (int(part) for part in tag[1:].split("-"))
    return np.array([(column - 1) * 100.0, (row - 1) * 100.0])


def test_simulated_reads_of_the_deployment_grid_locate_within_a_metre(tag_grid: Deployment) -> None:
    est = load_estimator(tag_grid)
    ids, xy = est.repository.arrays("floor")
    reader = ReaderModel(xy / 100, read_range=3.0, seed=5)
    errors = {name: [] for name in ("sa", "wa", "ml", "nls")}
    for i, truth in enumerate([(300.0, 200.0), (640.0, 410.0), (910.0, 555.0), (455.0, 333.0)] * 5):
        index, rss = reader.read((truth[0] / 100, truth[1] / 100))
        scan = TagList(
            terminal="p",
            seq=i,
            time=1.0,
            tags=tuple(DetectedTag(ids[k], float(r)) for k, r in zip(index, rss, strict=True)),
        )
        for name in errors:
            fix = est.estimate(scan, name)
            errors[name].append(((fix.x - truth[0]) ** 2 + (fix.y - truth[1]) ** 2) ** 0.5)
    for name, values in errors.items():
        assert sum(values) / len(values) < 100.0, name


def test_simulated_terminal_walks_inside_its_grid_at_its_speed(tag_grid: Deployment) -> None:
    terminal = find_terminal(tag_grid, "phone-1")  # 60 cm/s
    walker = open_device("terminal", "sim://", DeviceContext(name="phone-1", deployment=tag_grid, owner=terminal))
    assert isinstance(walker, SimulatedTerminal)
    previous = walker.position.copy()
    for _ in range(200):
        tags = walker.scan_tags(0.4, 0.5)
        x, y = walker.position
        assert 0.0 <= x <= 1200.0 and 0.0 <= y <= 800.0
        assert ((x - previous[0]) ** 2 + (y - previous[1]) ** 2) ** 0.5 <= 30.0 + 1e-9
        previous = walker.position.copy()
        assert all(tag.startswith("g") for tag in tags)
        assert list(tags.values()) == sorted(tags.values(), reverse=True)  # strongest first
        if tags:
            assert min(abs(walker.position - tag_grid_xy(tag)).max() for tag in tags) <= 300.0
    walker.close()


def test_a_simulated_terminal_needs_its_terminal_and_a_known_one_in_the_deployment(tag_grid: Deployment) -> None:
    with pytest.raises(ReaderSpecError, match="a simulated terminal is opened for a terminal of a deployment"):
        open_device("terminal", "sim://")
    with pytest.raises(LocationAgentError, match="no terminal 'nobody' in the deployment"):
        find_terminal(tag_grid, "nobody")
