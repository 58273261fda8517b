"""The recording format: records written and read back, a cut file read to its last whole line, bad files refused."""

from __future__ import annotations

import contextlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roomsense.protocol.recording import (
    FORMAT,
    MAX_LINE_BYTES,
    VERSION,
    End,
    Header,
    RecordingError,
    RecordingReader,
    Sample,
    Token,
    encode_record,
    hlc_seconds,
    retarget,
    sample_record,
)

HLC = "7718518949858149850/b7ca3b6450a6437ccf4319f73713b11d"
HEADER = Header(
    format=FORMAT,
    version=VERSION,
    site="lab",
    room="smart-room",
    prefix="lab/smart-room",
    keys="lab/smart-room/**",
    start=1797107735.0,
    start_hlc=HLC,
    recorder="b7ca3b6450a6437ccf4319f73713b11d",
)
POSE = b'{"type":"pose","object":"stand","seq":1,"time":1797107735.15,"x":42.75,"y":35.625}'


def lines_of(*records: object) -> list[bytes]:
    return [encode_record(record) for record in records]  # type: ignore[arg-type]


def read(lines: list[bytes]) -> tuple[RecordingReader, list[Sample | Token]]:
    reader = RecordingReader("rec.jsonl")
    return reader, list(reader.records(lines))


def a_recording() -> list[bytes]:
    return lines_of(
        HEADER,
        Token(time=1797107735.1, key="lab/smart-room/agents/object/stand", kind="put"),
        sample_record(
            1797107735.15,
            "lab/smart-room/objects/stand/pose",
            POSE,
            encoding="application/json;roomsense/pose",
            hlc=HLC,
        ),
        sample_record(
            1797107735.2, "lab/smart-room/raw/blob", b"\x00\xff\xfe binary", encoding="application/octet-stream"
        ),
        sample_record(1797107735.3, "lab/smart-room/raw/blob", b"", kind="delete"),
        Token(time=1797107736.0, key="lab/smart-room/agents/object/stand", kind="delete"),
        End(time=1797107736.1, samples=3, tokens=2),
    )


def test_records_read_back_as_written() -> None:
    reader, records = read(a_recording())
    assert reader.header == HEADER and reader.ended and not reader.cut
    token, pose, blob, deleted, gone = records
    assert token == Token(time=1797107735.1, key="lab/smart-room/agents/object/stand", kind="put")
    assert pose.key == "lab/smart-room/objects/stand/pose" and pose.payload_bytes() == POSE and not pose.base64
    assert pose.hlc == HLC and pose.encoding == "application/json;roomsense/pose"
    assert blob.base64 and blob.payload_bytes() == b"\x00\xff\xfe binary"
    assert deleted.kind == "delete" and deleted.payload_bytes() == b""
    assert gone.kind == "delete"


def test_a_line_is_json_other_tools_read() -> None:
    line = a_recording()[2]
    assert line.endswith(b"\n") and line.count(b"\n") == 1
    assert line.startswith(b'{"record":"sample","time":1797107735.15,"key":"lab/smart-room/objects/stand/pose"')
    assert b'"base64"' not in line  # written only when true


def test_a_recording_cut_in_a_line_reads_to_its_last_whole_record() -> None:
    lines = a_recording()[:4]
    lines[-1] = lines[-1][: len(lines[-1]) // 2]  # the writer died in the middle of this line
    reader, records = read(lines)
    assert reader.cut and not reader.ended
    assert [type(r) for r in records] == [Token, Sample]


def test_a_last_line_without_its_newline_counts_when_it_is_whole() -> None:
    lines = a_recording()[:3]
    lines[-1] = lines[-1].rstrip(b"\n")
    reader, records = read(lines)
    assert not reader.cut and len(records) == 2


def test_hlc_seconds_and_retarget() -> None:
    assert hlc_seconds(HLC) == pytest.approx(1797107735.15, abs=1e-3)
    assert hlc_seconds("soon") is None and hlc_seconds("12/zz") is None
    assert retarget("lab/smart-room/objects/tv/pose", "lab/smart-room", "lab/replay") == "lab/replay/objects/tv/pose"
    assert retarget("lab/smart-room", "lab/smart-room", "lab/replay") == "lab/replay"
    assert retarget("lab/smart-roomy/x", "lab/smart-room", "lab/replay") == "lab/smart-roomy/x"


def header_with(**fields: object) -> bytes:
    import msgspec

    return encode_record(msgspec.structs.replace(HEADER, **fields))


@pytest.mark.parametrize(
    ("lines", "says"),
    [
        ([], "the file is empty"),
        ([b"\n"], "the file is empty"),
        ([b"hello\n"], "line 1: not a recording record"),
        (lines_of(Token(time=1.0, key="a/b", kind="put")), "starts with its header, not a 'token' record"),
        ([header_with(format="mcap")], "format 'mcap' is not 'roomsense-recording'"),
        ([header_with(version=VERSION + 1)], f"version {VERSION + 1} is newer than this roomsense reads"),
        ([header_with(prefix="lab")], "prefix"),
        ([header_with(prefix="lab/other")], "is not '<site>/<room>'"),
    ],
)
def test_a_bad_header_is_refused_naming_the_file_and_line(lines: list[bytes], says: str) -> None:
    with pytest.raises(RecordingError, match=r"^rec\.jsonl") as raised:
        read(lines)
    assert says in str(raised.value)


def sample_line(**fields: object) -> bytes:
    base = {"time": 1797107735.2, "key": "lab/smart-room/objects/stand/pose", "kind": "put", "encoding": "", "hlc": ""}
    base.update(fields)
    import msgspec

    return msgspec.json.encode({"record": "sample", "payload": "", **base}) + b"\n"


@pytest.mark.parametrize(
    ("line", "says"),
    [
        (sample_line(key="lab/smart-room/objects/*/pose"), "is not concrete"),
        (sample_line(key="lab//x"), "has an empty chunk"),
        (sample_line(key="/lab/x"), "starts or ends with '/'"),
        (sample_line(hlc="tomorrow"), "is not a Zenoh timestamp"),
        (sample_line(payload="***", base64=True), "payload is not base64"),
        (sample_line(kind="merge"), "not a recording record"),
        (sample_line(time=-1.0), "not a recording record"),
        (sample_line(key="k" * 2000), "not a recording record"),
        (b"{" + b" " * MAX_LINE_BYTES + b"}\n", "longer than a record can be"),
        (encode_record(HEADER), "a second header"),
        (b'{"record":"sample",\n', "not a recording record"),
    ],
)
def test_a_bad_record_is_refused_with_its_line_number(line: bytes, says: str) -> None:
    lines = [*a_recording()[:2], line, a_recording()[2]]
    with pytest.raises(RecordingError, match=r"^rec\.jsonl: line 3: ") as raised:
        read(lines)
    assert says in str(raised.value)


def test_nothing_may_follow_the_end() -> None:
    lines = [*a_recording(), a_recording()[2]]
    with pytest.raises(RecordingError, match="line 8: a record after the 'end' record"):
        read(lines)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=200), max_size=6), st.booleans())
def test_any_bytes_are_read_or_refused_as_a_recording_error(garbage: list[bytes], with_header: bool) -> None:
    lines = ([encode_record(HEADER)] if with_header else []) + [g + b"\n" for g in garbage]
    with contextlib.suppress(RecordingError):
        read(lines)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 4000), max_size=8), st.integers(0, 80))
def test_the_bytes_may_come_in_pieces_of_any_size(cuts: list[int], cut_last: int) -> None:
    lines = a_recording()
    data = b"".join(lines)
    data = data[: len(data) - cut_last]  # perhaps cut in the end record, or in the token before it
    end = len(lines[-1])
    whole_lines = cut_last in (0, 1, end, end + 1)  # only newlines missing, or the end record missing whole
    _, whole = read([data])
    points = sorted({min(c, len(data)) for c in cuts})
    pieces = [data[a:b] for a, b in zip([0, *points], [*points, len(data)], strict=True)]
    reader, records = read(pieces)
    assert records == whole
    assert reader.cut == (not whole_lines) and reader.ended == (cut_last <= 1)
