"""Simulated physics and motion: carpets, scripted objects, interference, for tests, demos and sweeps."""

from roomsense.agents.errors import AgentError


class SimError(AgentError, ValueError):
    """A simulation is configured wrongly (a route without waypoints, a probability outside [0, 1], …)."""
