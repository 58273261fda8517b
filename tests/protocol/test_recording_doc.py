"""docs/recording.md's example is a real recording: every line decodes into its record and encodes back to itself."""

from __future__ import annotations

import re

import msgspec

from roomsense.protocol.recording import End, Header, Record, RecordingReader, Sample, Token, encode_record

from .conftest import ROOT

DOC = ROOT / "docs" / "recording.md"
BLOCK = re.compile(r"```jsonl\n(.*?)```", re.S)


def example() -> list[bytes]:
    (block,) = BLOCK.findall(DOC.read_text())
    return [line.encode() + b"\n" for line in block.splitlines()]


def test_the_example_reads_as_a_whole_recording() -> None:
    lines = example()
    reader = RecordingReader("docs/recording.md")
    records = list(reader.records(lines))
    assert isinstance(reader.header, Header) and reader.ended and not reader.cut
    assert [type(r) for r in records] == [Token, Sample, Sample, Sample, Token]
    pose, blob, deleted = (r for r in records if isinstance(r, Sample))
    assert pose.payload_bytes().startswith(b'{"type":"pose","object":"stand"')
    assert blob.base64 and blob.payload_bytes() == b"\x00\xffbinary"
    assert deleted.kind == "delete"
    end = msgspec_decode(lines[-1])
    assert (end.samples, end.tokens) == (3, 2)


def test_every_line_encodes_back_to_its_bytes() -> None:
    for line in example():
        assert encode_record(msgspec_decode(line)) == line


def msgspec_decode(line: bytes) -> Header | Sample | Token | End:
    return msgspec.json.decode(line, type=Record)  # type: ignore[no-any-return]
