"""Every simulator of the sim wing raises the one :class:`SimulationError` of the runtime."""

from __future__ import annotations

import pytest

from roomsense.agents.runtime import AgentError, SimulationError
from roomsense.agents.sim.carpet import ReadPhysics
from roomsense.agents.sim.interference import SimParams, simulate
from roomsense.agents.sim.interference_figures import figure
from roomsense.agents.sim.motion import Motion
from roomsense.protocol.deployment import MotionConfig


@pytest.mark.parametrize(
    ("setup", "words"),
    [
        (lambda: ReadPhysics(radius_cm=-1.0), "read radius must be > 0 cm"),
        (lambda: Motion(MotionConfig(route="waypoints")), "needs at least one waypoint"),
        (lambda: SimParams(spacing=0.0), "simulation parameter spacing = 0.0 is out of range"),
        (lambda: simulate(SimParams(), 0), "runs must be >= 1"),
        (lambda: figure("11"), "unknown figure '11'"),
    ],
)
def test_a_wrong_simulation_setup_is_the_one_simulation_error(setup, words: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SimulationError, match=words) as info:
        setup()
    assert isinstance(info.value, AgentError) and isinstance(info.value, ValueError)
