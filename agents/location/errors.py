"""Exceptions raised by :mod:`roomsense.agents.location`."""

from __future__ import annotations

from roomsense.agents.runtime.errors import AgentError, QueryRefused


class LocationAgentError(AgentError):
    """A location server or terminal agent cannot run as configured; the message says what is wrong."""


class TagListError(LocationAgentError, QueryRefused):
    """A tag list the location server cannot use (no payload, another terminal than its key names)."""


class EstimateQueryError(LocationAgentError):
    """A query to the location server got no estimate back (an error reply or no reply at all)."""
