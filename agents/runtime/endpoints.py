"""``HOST:PORT`` strings and shared secrets, parsed one way for every agent and flag."""

from __future__ import annotations

from roomsense.protocol.deployment import Deployment

from .errors import UsageError


def parse_host_port(text: str, *, what: str = "address", default_host: str | None = None) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) as ``(host, port)``; ``:PORT`` takes ``default_host`` when one is given.

    A malformed value is a :class:`UsageError` naming ``what`` (the flag or setting it came from).
    """
    host, sep, port = text.strip().rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not host and default_host is not None:
        host = default_host
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        example = "127.0.0.1:6200"
        raise UsageError(f"{what} {text!r} must be HOST:PORT with a port from 1 to 65535 (e.g. {example})")
    return host, int(port)


def read_secret(deployment: Deployment, value: str, file: str, *, what: str) -> str | None:
    """A shared secret given inline (``value``) or in a file (``file``, relative to the deployment's folder).

    ``None`` when neither is set. An unreadable file is a :class:`UsageError` naming the setting and the path.
    """
    if value:
        return value
    if not file:
        return None
    path = deployment.resolve(file)
    try:
        return path.read_text().strip()
    except OSError as exc:
        raise UsageError(f"cannot read {what} {path}: {exc.strerror}") from None
