"""The exception hierarchy of :mod:`roomsense.agents`: every error an agent raises to a user derives from it.

Each wing adds its own branch (``ContextError``, ``HistoryError``, ``FloorError`` …) below
:class:`AgentError`; the CLI prints any of them as ``roomsense: error: <message>`` and exits 2.
"""


class AgentError(Exception):
    """Base class of every error raised by roomsense.agents."""


class UsageError(AgentError):
    """A command line or option is wrong; the CLI prints it and exits with status 2."""


class SessionError(AgentError):
    """A Zenoh session or router could not be configured or opened."""


class StoppedWaiting(SessionError):
    """A stop (SIGINT, SIGTERM) came while a session waited for its router: not a failure, the wish to stop."""


class QueryRefused(AgentError):
    """A query an agent will not answer (unknown key, bad parameter); the error reply carries this message.

    Each wing's query errors derive from it, so the runtime answers them all the same way.
    """


class DatabaseError(AgentError):
    """A database file cannot be opened, migrated or written; the message names the database."""


class SimulationError(AgentError, ValueError):
    """A simulation (a carpet, a floor, an interference sweep) is set up wrongly; the message names the setting."""


class LauncherError(AgentError):
    """A child agent could not be started."""
