"""The object wing's exceptions, below the runtime's :class:`~roomsense.agents.runtime.errors.AgentError`."""

from __future__ import annotations

from roomsense.agents.runtime.errors import AgentError, QueryRefused


class ObjectAgentError(AgentError):
    """The object agent cannot run: its object, a reader, the estimator or a setting is wrong."""


class StateQueryRefused(ObjectAgentError, QueryRefused):
    """A state query with a bad parameter (``since``, ``kind``); the error reply carries the message."""
