"""Why a sample is refused: one name per check, counted per reason in ``context/stats`` and ``history/stats``.

A refusal is a :class:`SampleRefused` (a :class:`~roomsense.protocol.errors.ProtocolError`)
carrying its :attr:`~SampleRefused.reason` (one of the names below) and a message that says
what was wrong. Decode-time constraint failures (msgspec's ``Expected `int` >= 0 - at `$.seq```)
are mapped onto the same names by :func:`reason_of_decode_error`, so a negative seq is
``seq out of range`` whether msgspec or the validator caught it.
"""

from __future__ import annotations

import re

from roomsense.protocol.errors import ProtocolError

TOO_LARGE = "payload too large"
UNDECODABLE = "undecodable payload"
SEQ = "seq out of range"
TIME = "time out of range"
TIMESTAMP = "time off its timestamp"
NO_TIMESTAMP = "no timestamp"
BOUNDS = "out of bounds"
HEADING = "bad heading"
SIGMA = "bad sigma"
OVERSIZED = "oversized field"
FIELD = "field out of range"
UNKNOWN_OBJECT = "unknown object"
BAD_ID = "bad object id"
SPOOFED = "spoofed"
NO_AGENT = "no live agent"
NOT_REPORTER = "not its reporter"
HAS_AGENT = "has an agent of its own"

REASONS = (
    TOO_LARGE,
    UNDECODABLE,
    SEQ,
    TIME,
    TIMESTAMP,
    NO_TIMESTAMP,
    BOUNDS,
    HEADING,
    SIGMA,
    OVERSIZED,
    FIELD,
    UNKNOWN_OBJECT,
    BAD_ID,
    SPOOFED,
    NO_AGENT,
    NOT_REPORTER,
    HAS_AGENT,
)
"""Every reason a sample can be refused for."""


class SampleRefused(ProtocolError):
    """A sample that does not count: :attr:`reason` names the check, the message what was wrong and where."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


_FIELD_REASONS = {
    "object": BAD_ID,
    "seq": SEQ,
    "time": TIME,
    "x": BOUNDS,
    "y": BOUNDS,
    "heading": HEADING,
    "sigma_xy": SIGMA,
    "sigma_heading": SIGMA,
}
_LAST_FIELD = re.compile(r"\.([A-Za-z_]+)(?:\[\d+\])*`\s*$")
_CONSTRAINT = ("Expected `int` >=", "Expected `int` <=", "Expected `float` >=", "Expected `float` <=", "of length")


def reason_of_decode_error(message: str) -> str:
    """The reason for a decode error's text: a constraint broken on a known field, else :data:`UNDECODABLE`."""
    constraint = "out of range" in message or any(part in message for part in _CONSTRAINT)
    if not constraint:
        return UNDECODABLE
    found = _LAST_FIELD.search(message)
    if found is None:
        return UNDECODABLE
    reason = _FIELD_REASONS.get(found.group(1))
    if reason is not None:
        return reason
    return OVERSIZED if "of length" in message else FIELD
