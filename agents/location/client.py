"""Asking the location server for an estimate: a Zenoh get with the TagList as payload."""

from __future__ import annotations

import zenoh

from roomsense.protocol import codec
from roomsense.protocol.errors import DecodeError
from roomsense.protocol.keys import Keys
from roomsense.protocol.location.algorithms import check_algorithm
from roomsense.protocol.messages import LocationEstimate, TagList

from .errors import EstimateQueryError


def request_estimate(
    session: zenoh.Session,
    keys: Keys,
    taglist: TagList,
    *,
    algorithm: str | None = None,
    timeout: float = 5.0,
) -> LocationEstimate:
    """The first estimate any location server returns; :class:`EstimateQueryError` on an error or no reply."""
    selector = keys.location("estimate")
    if algorithm:
        selector += f"?algorithm={check_algorithm(algorithm)}"
    replies = session.get(
        selector, payload=codec.encode(taglist), encoding=codec.encoding_for(taglist), timeout=timeout
    )
    errors: list[str] = []
    for reply in replies:
        sample = reply.ok
        if sample is None:
            errors.append(reply.err.payload.to_bytes().decode("utf-8", "replace") if reply.err else "error reply")
            continue
        try:
            return codec.decode(sample.payload.to_bytes(), LocationEstimate, codec.format_of(str(sample.encoding)))
        except DecodeError as exc:
            errors.append(str(exc))
    if errors:
        raise EstimateQueryError(f"{selector}: terminal {taglist.terminal!r}: {'; '.join(errors)}")
    raise EstimateQueryError(f"{selector}: no location server answered within {timeout} s")
