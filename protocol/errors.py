"""Exceptions raised by :mod:`roomsense.protocol`."""


class ProtocolError(Exception):
    """Base class of every error raised by roomsense.protocol."""


class DecodeError(ProtocolError, ValueError):
    """A payload could not be decoded into a known message."""


class FormatError(ProtocolError, ValueError):
    """A payload format other than ``json`` and ``msgpack`` was asked for."""


class KeyExprError(ProtocolError, ValueError):
    """A key expression does not follow the roomsense key scheme."""


class ConfigError(ProtocolError, ValueError):
    """A deployment file is malformed; the message names the file and the field path."""

    def __init__(self, message: str, *, source: str = "", path: str = "") -> None:
        self.source = source
        self.path = path
        where = ": ".join(part for part in (source, path) if part)
        super().__init__(f"{where}: {message}" if where else message)


class GeometryError(ProtocolError, ValueError):
    """A carpet cell or coordinate is outside the carpet it names."""


class EstimationError(ProtocolError):
    """A pose cannot be estimated: the reads, the object's readers or the estimator asked for are wrong."""
