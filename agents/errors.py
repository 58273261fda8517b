"""Exceptions raised by :mod:`roomsense.agents`."""


class AgentError(Exception):
    """Base class of every error raised by roomsense.agents."""


class UsageError(AgentError):
    """A command line or option is wrong; the CLI prints it and exits with status 2."""
