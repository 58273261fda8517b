"""The thresholds of ``[context]``: a bad one names the field."""

from __future__ import annotations

import pytest

from roomsense.agents.context.errors import ContextError
from roomsense.agents.context.state import StateSettings
from roomsense.agents.runtime.errors import AgentError


def test_bad_settings_name_the_field() -> None:
    with pytest.raises(ContextError, match=r"\[context\] proximity_cm must be > 0"):
        StateSettings(proximity_cm=0.0)
    with pytest.raises(ContextError, match="zone_sigma_k must be >= 0"):
        StateSettings(zone_sigma_k=-1.0)
    with pytest.raises(ContextError, match="facing_deg"):
        StateSettings(facing_deg=270.0)
    assert issubclass(ContextError, AgentError)
