"""Rows the store could not take, set aside with the reason instead of failing the batch they came in.

A quarantined row keeps its stream, source, object and seq (as text: it may be
what was wrong), its arrival time, its payload (the first
:data:`PAYLOAD_BYTES` of it, with its full size) and the reason. The table
keeps the latest :data:`KEEP` of them; ``history/quarantine`` lists them,
newest first.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

from .records import EventRow, PoseRow

PAYLOAD_BYTES = 64 * 1024
"""How much of a quarantined row's payload is kept."""
KEEP = 10_000
"""Quarantined rows the table keeps (the oldest beyond are deleted)."""
TEXT_CHARS = 1000
"""How much of a quarantined row's text fields is kept."""


class Refused(NamedTuple):
    """A row the store could not take, and why."""

    row: object
    reason: str


class QuarantineRecord(NamedTuple):
    """A quarantine table's row, every field storable whatever the refused row held."""

    at: float
    stream: str
    source: str
    object: str
    seq: str
    arrival: float | None
    size: int
    payload: bytes
    reason: str


def record(refused: Refused, at: float) -> QuarantineRecord:
    """The quarantine row of ``refused``, its values made storable (text escaped, numbers checked, payload cut)."""
    row = refused.row
    fields: Sequence[Any]
    if type(row) is PoseRow:
        fields = ("object", row[0], row[0], row[1], row[3], row[9])
    elif type(row) is EventRow:
        fields = (row[0], row[1], row[2], row[3], row[6], row[8])
    else:
        fields = ("?", "?", _shown(row), "", None, b"")
    stream, source, object_id, seq, arrival, payload = fields
    finite: Any = arrival
    arrival = finite if type(finite) in (int, float) and math.isfinite(finite) else None
    data = _bytes(payload)
    return QuarantineRecord(
        at=at,
        stream=_text(stream),
        source=_text(source),
        object=_text(object_id),
        seq=_text(seq),
        arrival=None if arrival is None else float(arrival),
        size=len(data),
        payload=data[:PAYLOAD_BYTES],
        reason=_text(refused.reason),
    )


def _text(value: object) -> str:
    """``value`` as text any database stores: no lone surrogates, no NUL, at most :data:`TEXT_CHARS`."""
    text = value if type(value) is str else repr(value)
    safe = text.encode("utf-8", "backslashreplace").decode("utf-8").replace("\x00", "\\x00")
    return safe[:TEXT_CHARS]


def _bytes(payload: object) -> bytes:
    if type(payload) is bytes:
        return payload
    if isinstance(payload, bytes | bytearray | memoryview):
        return bytes(payload)
    return _text(payload).encode()


def _shown(value: object) -> str:
    return f"{type(value).__name__}: {value!r}"


def listing(rows: Sequence[tuple[Any, ...]], preview: int = 4096) -> list[dict[str, Any]]:
    """The ``history/quarantine`` reply of quarantine table rows ``(id, at, stream, …, reason)``."""
    out: list[dict[str, Any]] = []
    for qid, at, stream, source, object_id, seq, arrival, size, payload, reason in rows:
        data = bytes(payload)
        out.append(
            {
                "id": qid,
                "at": at,
                "stream": stream,
                "source": source,
                "object": object_id,
                "seq": seq,
                "arrival": arrival,
                "reason": reason,
                "size": size,
                "payload": data[:preview].decode("utf-8", "replace"),
                "truncated": size > min(len(data), preview),
            }
        )
    return out
