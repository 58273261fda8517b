"""The recording format: a room's samples as JSON lines, a header first (``roomsense record`` writes it).

One JSON object per line, each tagged by ``record``::

    {"record":"header","format":"roomsense-recording","version":1,"site":"lab","room":"smart-room",...}
    {"record":"token","time":1797107735.1,"key":"lab/smart-room/agents/object/tv","kind":"put"}
    {"record":"sample","time":1797107735.15,"key":"lab/smart-room/objects/tv/pose","kind":"put",
     "encoding":"application/json;roomsense/pose","hlc":"7718…/b7ca…","payload":"{\\"type\\":\\"pose\\",…}"}
    {"record":"end","time":1797107795.2,"samples":612,"tokens":4}

Every line is whole or absent: a writer appends and flushes line by line, so a recording cut by a
crash reads up to its last whole line (:attr:`RecordingReader.cut` says it was cut; ``end`` is missing).

A file that comes in is untrusted: :class:`RecordingReader` bounds every line and field, checks that
keys are concrete key expressions and that times and timestamps are well formed, and raises a
:class:`RecordingError` naming the file, the line and the remedy. Pure: the caller reads the bytes.
docs/recording.md describes the format for other tools.
"""

from __future__ import annotations

import binascii
import re
from collections.abc import Iterable, Iterator
from typing import Annotated, Literal

import msgspec

from .errors import ProtocolError
from .keys import Keys
from .messages import HLC_MAX, TIME_MAX_S

FORMAT = "roomsense-recording"
VERSION = 1
"""The version this module writes; it reads every version up to it."""

MAX_PAYLOAD_BYTES = 16 * 1024 * 1024
"""A payload's bytes at most (Zenoh's own message limit on roomsense sessions)."""
MAX_LINE_BYTES = MAX_PAYLOAD_BYTES * 2 + 64 * 1024
"""A line at most: a payload escaped as a JSON string (or as base64) and the record's other fields."""
KEY_MAX = 1024
ENCODING_MAX = 256
TEXT_MAX = 1024
KEYS_CACHED = 100_000

Kind = Literal["put", "delete"]
Time = Annotated[float, msgspec.Meta(ge=0.0, le=TIME_MAX_S)]
Key = Annotated[str, msgspec.Meta(min_length=1, max_length=KEY_MAX)]
Text = Annotated[str, msgspec.Meta(max_length=TEXT_MAX)]
Count = Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1)]

_HLC = re.compile(r"[0-9]{1,20}/[0-9a-fA-F]{1,32}")
_NTP_FRACTION = 2.0**-32


class RecordingError(ProtocolError):
    """A recording that cannot be read: names the file, the line and what to do."""


class Header(msgspec.Struct, frozen=True, tag="header", tag_field="record", kw_only=True):
    """The first line: what was recorded, where and when."""

    format: Text
    version: Annotated[int, msgspec.Meta(ge=1)]
    site: Text
    room: Text
    prefix: Text
    """The room's key prefix ``<site>/<room>``; ``roomsense replay --prefix`` replaces it."""
    keys: Key
    """The key expression recorded (``<prefix>/**`` by default)."""
    start: Time
    """When the recording began: Unix seconds of the recorder's HLC clock."""
    start_hlc: Annotated[str, msgspec.Meta(max_length=HLC_MAX)] = ""
    recorder: Text = ""
    """The Zenoh id of the recording session."""
    software: Text = ""


class Sample(msgspec.Struct, frozen=True, tag="sample", tag_field="record", kw_only=True, omit_defaults=True):
    """One sample as it arrived: key, kind, encoding, timestamp and payload."""

    time: Time
    """Unix seconds of the sample's timestamp (the publisher's HLC clock), or of its arrival without one."""
    key: Key
    kind: Kind
    encoding: Annotated[str, msgspec.Meta(max_length=ENCODING_MAX)]
    hlc: Annotated[str, msgspec.Meta(max_length=HLC_MAX)]
    """The sample's Zenoh timestamp as text, ``"<NTP64>/<zenoh id>"`` (``""``: it had none)."""
    payload: str
    """The payload: its UTF-8 text, or base64 when :attr:`base64` is true (bytes that are no UTF-8)."""
    base64: bool = False
    """Written only when true."""

    def payload_bytes(self) -> bytes:
        return binascii.a2b_base64(self.payload, strict_mode=True) if self.base64 else self.payload.encode()


class Token(msgspec.Struct, frozen=True, tag="token", tag_field="record", kw_only=True):
    """A liveliness token of the room appeared (``put``) or went (``delete``), at ``time`` (recorder's clock)."""

    time: Time
    key: Key
    kind: Kind


class End(msgspec.Struct, frozen=True, tag="end", tag_field="record", kw_only=True):
    """The last line of a recording that was stopped, not cut: how many records came before it."""

    time: Time
    samples: Count = 0
    tokens: Count = 0


Record = Header | Sample | Token | End

_encoder = msgspec.json.Encoder()
_decoder = msgspec.json.Decoder(Record)
_batch_decoder = msgspec.json.Decoder(list[Record])


# ---------------------------------------------------------------- writing


def sample_record(
    time: float, key: str, payload: bytes, *, kind: Kind = "put", encoding: str = "", hlc: str = ""
) -> Sample:
    """A :class:`Sample` for ``payload``: kept as text when it is UTF-8 (roomsense's JSON), else base64."""
    try:
        return Sample(time=time, key=key, kind=kind, encoding=encoding, hlc=hlc, payload=payload.decode())
    except UnicodeDecodeError:
        text = binascii.b2a_base64(payload, newline=False).decode("ascii")
        return Sample(time=time, key=key, kind=kind, encoding=encoding, hlc=hlc, payload=text, base64=True)


def encode_record(record: Record) -> bytes:
    """One record as its line, ``\\n`` included."""
    return _encoder.encode(record) + b"\n"


def hlc_seconds(hlc: str) -> float | None:
    """Unix seconds of a Zenoh timestamp's text (``"<NTP64>/<zenoh id>"``), ``None`` when it is not one."""
    if not _HLC.fullmatch(hlc):
        return None
    return int(hlc.split("/", 1)[0]) * _NTP_FRACTION


# ---------------------------------------------------------------- reading


def retarget(key: str, old_prefix: str, new_prefix: str) -> str:
    """``key`` with ``old_prefix`` replaced by ``new_prefix`` (keys outside ``old_prefix`` stay as they are)."""
    if key == old_prefix:
        return new_prefix
    if key.startswith(old_prefix + "/"):
        return new_prefix + key[len(old_prefix) :]
    return key


def _check_key(key: str) -> str | None:
    """What is wrong with ``key`` as a concrete key expression, or ``None``."""
    if key.startswith("/") or key.endswith("/"):
        return "starts or ends with '/'"
    for chunk in key.split("/"):
        if not chunk:
            return "has an empty chunk"
        if any(c in chunk for c in "*$?#"):
            return f"is not concrete (chunk {chunk!r})"
    return None


class RecordingReader:
    """Reads a recording's lines (``bytes``, each with its ``\\n``) into checked records, the header first.

    ``source`` names the file in errors. After the iteration, :attr:`cut` tells a recording that ended
    in a partial line (a crash while writing: everything before it was read) and :attr:`ended` one that
    closed with its ``end`` record.
    """

    def __init__(self, source: str) -> None:
        self.source = source
        self.header: Header | None = None
        self.cut = False
        self.ended = False
        self.lines = 0
        self._keys: set[str] = set()
        """Keys already found concrete (a room has few)."""

    def _error(self, number: int, what: str) -> RecordingError:
        return RecordingError(f"{self.source}: line {number}: {what}")

    def read_header(self, line: bytes) -> Header:
        """The first line, checked: a roomsense recording of a version this module reads."""
        self.lines = 1
        if not line.strip():
            raise RecordingError(f"{self.source}: the file is empty or starts with an empty line: not a recording")
        record = self._decode(line, 1, last=False)
        if not isinstance(record, Header):
            raise self._error(
                1,
                f"a recording starts with its header, not a {_record_name(record)!r} record; "
                "is this a file `roomsense record` wrote?",
            )
        if record.format != FORMAT:
            raise self._error(1, f"format {record.format!r} is not {FORMAT!r}: not a roomsense recording")
        if record.version > VERSION:
            raise self._error(
                1, f"version {record.version} is newer than this roomsense reads ({VERSION}): upgrade roomsense"
            )
        try:
            keys = Keys(record.prefix)
        except ProtocolError as exc:
            raise self._error(1, f"prefix: {exc}") from None
        if keys.site_wide_scope or record.prefix != f"{record.site}/{record.room}":
            raise self._error(
                1, f"prefix {record.prefix!r} is not '<site>/<room>' of site {record.site!r}, room {record.room!r}"
            )
        self.header = record
        return record

    def records(self, chunks: Iterable[bytes]) -> Iterator[Sample | Token]:
        """The samples and tokens of a recording's bytes, given in pieces of any size (lines, or blocks of a file).

        The header (the first line, unless :meth:`read_header` had it) becomes :attr:`header`. A last piece
        without its newline that is no record is a cut (:attr:`cut`), not an error.
        """
        for batch in self.batches(chunks):
            yield from batch

    def batches(self, chunks: Iterable[bytes]) -> Iterator[list[Sample | Token]]:
        """:meth:`records` a list at a time: the whole lines of each piece, decoded and checked together."""
        pending = b""
        for chunk in chunks:
            data = pending + chunk if pending else chunk
            end = data.rfind(b"\n")
            if end < 0:
                pending = data
            else:
                pending = data[end + 1 :]
                lines = data[:end].split(b"\n")
                if self.header is None:
                    self.read_header(lines[0])
                    del lines[0]
                if lines:
                    yield self._lines(lines)
            if len(pending) > MAX_LINE_BYTES:
                raise self._error(self.lines + 1, f"a line longer than a record can be ({MAX_LINE_BYTES} bytes)")
        if self.header is None:
            self.read_header(pending)
            return
        if pending.strip():
            try:
                _decoder.decode(pending)
            except (msgspec.DecodeError, msgspec.ValidationError):
                self.cut = True  # the writer stopped in the middle of its last line
                return
            yield self._lines([pending])

    def _lines(self, lines: list[bytes]) -> list[Sample | Token]:
        """Whole lines (without their newlines), decoded and checked; the first is line ``self.lines + 1``."""
        first = self.lines + 1
        try:
            if max(map(len, lines)) > MAX_LINE_BYTES:
                raise ValueError("a line too long")
            records = _batch_decoder.decode(b"[" + b",".join(lines) + b"]")
            if len(records) != len(lines):
                raise ValueError("a line with more than one record")
        except (msgspec.DecodeError, msgspec.ValidationError, ValueError):
            for i, line in enumerate(lines):  # one line at a time, to name the bad one
                self._decode(line, first + i, last=False)
            raise self._error(first, "these lines are no list of records") from None
        keys = self._keys
        hlc_form = _HLC.fullmatch
        checked: list[Sample | Token] = []
        append = checked.append
        for index, record in enumerate(records):
            if self.ended:
                raise self._error(first + index, "a record after the 'end' record: two recordings in one file?")
            if isinstance(record, Sample):
                if record.key not in keys:
                    self._check_key(record.key, first + index)
                if record.hlc and hlc_form(record.hlc) is None:
                    raise self._error(
                        first + index, f"hlc {record.hlc!r} is not a Zenoh timestamp '<NTP64>/<zenoh id>'"
                    )
                if record.base64:
                    self._check_base64(record, first + index)
                append(record)
            elif isinstance(record, Token):
                if record.key not in keys:
                    self._check_key(record.key, first + index)
                append(record)
            elif isinstance(record, End):
                self.ended = True
            else:
                raise self._error(
                    first + index, "a second header: two recordings in one file? Record each to its own file"
                )
        self.lines = first + len(lines) - 1
        return checked

    def _check_key(self, key: str, number: int) -> None:
        bad = _check_key(key)
        if bad is not None:
            raise self._error(number, f"key {key!r} {bad}")
        if len(self._keys) < KEYS_CACHED:
            self._keys.add(key)

    def _check_base64(self, record: Sample, number: int) -> None:
        try:
            size = len(record.payload_bytes())
        except binascii.Error as exc:
            raise self._error(number, f"payload is not base64: {exc}") from None
        if size > MAX_PAYLOAD_BYTES:
            raise self._error(number, f"payload of {size} bytes is over {MAX_PAYLOAD_BYTES}")

    def _decode(self, line: bytes, number: int, *, last: bool) -> Record:
        if not line.strip():
            raise self._error(number, "an empty line: not a recording record")
        if len(line) > MAX_LINE_BYTES:
            raise self._error(number, f"{len(line)} bytes is longer than a record can be ({MAX_LINE_BYTES})")
        try:
            return _decoder.decode(line)
        except (msgspec.DecodeError, msgspec.ValidationError) as exc:
            raise self._error(number, f"not a recording record: {exc}") from None


def _record_name(record: Record) -> str:
    return {Header: "header", Sample: "sample", Token: "token", End: "end"}[type(record)]


__all__ = [
    "FORMAT",
    "MAX_LINE_BYTES",
    "MAX_PAYLOAD_BYTES",
    "VERSION",
    "End",
    "Header",
    "Record",
    "RecordingError",
    "RecordingReader",
    "Sample",
    "Token",
    "encode_record",
    "hlc_seconds",
    "retarget",
    "sample_record",
]
