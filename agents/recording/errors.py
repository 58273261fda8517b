"""The recording wing's errors: a file that cannot be written or read, a replay that would disturb a live room."""

from roomsense.agents.runtime import AgentError


class RecordingFileError(AgentError):
    """A recording file cannot be created, written or opened; the message names the file and the remedy."""


class ReplayRefused(AgentError):
    """A replay that would mix a recording with a live room (its objects' tokens are held in the target prefix)."""
