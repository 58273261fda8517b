"""Exceptions raised by the context-management agent."""

from __future__ import annotations

from roomsense.agents.runtime.errors import AgentError, QueryRefused


class ContextError(AgentError):
    """Base class of the context agent's errors."""


class QueryError(ContextError, QueryRefused):
    """A context query names an unknown key or carries a bad parameter; the message says which."""
