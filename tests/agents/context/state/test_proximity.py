"""Proximity: near pairs begin within proximity_cm and end beyond it plus the hysteresis."""

from __future__ import annotations

import math
import random

import pytest

from roomsense.agents.context.state import ContextState, StateSettings
from roomsense.protocol.messages import ProximityBegan, ProximityEnded

from .conftest import Poser, kinds


def test_proximity_begins_and_ends_with_hysteresis() -> None:
    state = ContextState(StateSettings(proximity_cm=100.0, proximity_hysteresis_cm=10.0))
    a, b = Poser("a"), Poser("b")
    state.update_pose(a(0.0, 0.0))
    assert state.update_pose(b(150.0, 0.0)) == []
    events = state.update_pose(b(99.0, 0.0))
    assert kinds(events) == [ProximityBegan]
    assert (events[0].object, events[0].other) == ("b", "a")
    assert events[0].distance == pytest.approx(99.0)
    assert state.view("a")["near"] == ["b"]
    assert state.update_pose(b(109.0, 0.0)) == []  # inside the hysteresis band
    events = state.update_pose(a(-2.0, 0.0))  # the other one moves away
    assert kinds(events) == [ProximityEnded]
    assert events[0].distance == pytest.approx(111.0)
    assert state.near_pairs() == []


def test_proximity_across_grid_cells_and_far_jumps() -> None:
    state = ContextState(StateSettings(proximity_cm=50.0, proximity_hysteresis_cm=5.0))
    a, b = Poser("a"), Poser("b")
    state.update_pose(a(109.0, 109.0))
    assert kinds(state.update_pose(b(111.0, 111.0))) == [ProximityBegan]  # different cells, same pair
    assert kinds(state.update_pose(b(5000.0, -3000.0))) == [ProximityEnded]


def test_proximity_matches_brute_force_on_a_random_walk() -> None:
    rng = random.Random(7)
    settings = StateSettings(proximity_cm=60.0, proximity_hysteresis_cm=0.0)
    state = ContextState(settings)
    posers = [Poser(f"o{i}") for i in range(30)]
    where: dict[str, tuple[float, float]] = {}
    for _ in range(2000):
        poser = rng.choice(posers)
        x, y = rng.uniform(0, 600), rng.uniform(0, 600)
        where[poser.object_id] = (x, y)
        state.update_pose(poser(x, y))
    expected = sorted((a, b) for a in where for b in where if a < b and math.dist(where[a], where[b]) <= 60.0)
    assert [(a, b) for a, b, _ in state.near_pairs()] == expected
    assert all(d == pytest.approx(math.dist(where[a], where[b])) for a, b, d in state.near_pairs())
