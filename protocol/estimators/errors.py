"""Exceptions of the pose estimators.

"No fix" is not an error: the estimators answer :class:`~.result.NoFix` (and
:func:`~.api.estimate` answers ``None``) when the reads are too few or disagree.
These exceptions mean the input itself is wrong.
"""

from __future__ import annotations

from roomsense.protocol.errors import EstimationError, GeometryError


class BadReadError(EstimationError, ValueError):
    """One read of a scan cannot be used; ``reader`` names it."""

    def __init__(self, reader: str, message: str) -> None:
        self.reader = reader
        super().__init__(f"reader {reader}: {message}")


class UnknownReaderError(BadReadError):
    """The read names a reader the object does not have."""


class DuplicateReadError(BadReadError):
    """The same reader answered twice in one scan."""


class UnknownTagError(BadReadError):
    """A UID-only read whose UID is not in the deployment's tag map."""


class BadCellError(BadReadError, GeometryError):
    """The read's carpet cell lies outside the carpet (or names another carpet)."""


class LayoutError(EstimationError, ValueError):
    """The object's readers do not fit what an estimator needs (e.g. the paper's four corners)."""


class UnknownEstimatorError(EstimationError, ValueError):
    """No estimator has the name asked for; the message lists the known ones."""


class BadBatchError(EstimationError, ValueError):
    """The arrays given to a batch estimate do not fit the object's readers or hold a non-finite read point."""
