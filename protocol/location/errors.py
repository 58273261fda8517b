"""Exceptions raised by :mod:`roomsense.protocol.location`."""

from __future__ import annotations

from roomsense.protocol.errors import EstimationError, ProtocolError


class LocationError(ProtocolError):
    """Base class of every error raised by the tag-grid positioning code."""


class NoTagsError(LocationError, EstimationError):
    """A tag list holds no tag the repository knows, so no position can be estimated."""


class RepositoryError(LocationError, ValueError):
    """A tag-position repository (a grid or its CSV) is malformed; the message says where."""


class UnknownAlgorithmError(LocationError, ValueError):
    """A positioning algorithm name is not one of ``sa``, ``wa``, ``ml``, ``nls``."""
