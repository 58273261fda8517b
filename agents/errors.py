"""Exceptions raised by :mod:`roomsense.agents` (moving to :mod:`roomsense.agents.runtime.errors`)."""

from roomsense.agents.runtime.errors import AgentError, UsageError

__all__ = ["AgentError", "UsageError"]
