"""Exceptions raised by the building context agent."""

from __future__ import annotations

from roomsense.agents.runtime.errors import AgentError, QueryRefused


class BuildingError(AgentError):
    """Base class of the building context agent's errors."""


class QueryError(BuildingError, QueryRefused):
    """A building context query names an unknown key, object or room, or carries a bad parameter."""
