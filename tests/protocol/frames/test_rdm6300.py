"""The RDM6300 frame codec and incremental parser, fed real frames, corrupted frames and byte soup."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roomsense.protocol.frames import rdm6300 as rdm
from roomsense.protocol.frames.errors import FrameFormatError
from roomsense.protocol.frames.reject import Reject

UID = "1A62E3086C"


def frames_of(items: list) -> list[rdm.Rdm6300Frame]:
    return [item for item in items if isinstance(item, rdm.Rdm6300Frame)]


def rejects_of(items: list) -> list[Reject]:
    return [item for item in items if isinstance(item, Reject)]


def test_ascii_frame_has_the_documented_bytes() -> None:
    frame = rdm.encode(UID)
    assert frame == b"\x02" + b"1A62E3086C" + b"FF" + b"\x03"
    assert len(frame) == rdm.ASCII_FRAME_LEN


def test_binary_variant_has_a_checksum_byte() -> None:
    frame = rdm.encode(UID, "binary")
    assert frame == b"\x02" + b"1A62E3086C" + b"\xff\x03"
    assert len(frame) == rdm.BINARY_FRAME_LEN


@pytest.mark.parametrize("variant", ["ascii", "binary"])
def test_parser_decodes_both_variants(variant: rdm.Variant) -> None:
    parser = rdm.Rdm6300Parser()
    (frame,) = parser.feed(rdm.encode(UID, variant))
    assert isinstance(frame, rdm.Rdm6300Frame)
    assert (frame.uid, frame.version, frame.tag, frame.variant) == (UID, 0x1A, 0x62E3086C, variant)


def test_lower_case_hex_is_accepted() -> None:
    parser = rdm.Rdm6300Parser()
    (frame,) = parser.feed(b"\x02" + b"1a62e3086c" + b"ff" + b"\x03")
    assert isinstance(frame, rdm.Rdm6300Frame) and frame.uid == UID


@pytest.mark.parametrize("chunk_size", [1, 2, 3, 5, 13, 14, 100])
def test_frames_split_across_chunks_all_arrive(chunk_size: int) -> None:
    stream = rdm.encode(UID) + rdm.encode("0F00A1B2C3", "binary") + rdm.encode(UID)
    parser = rdm.Rdm6300Parser()
    out = []
    for i in range(0, len(stream), chunk_size):
        out += parser.feed(stream[i : i + chunk_size])
    assert [f.uid for f in frames_of(out)] == [UID, "0F00A1B2C3", UID]
    assert rejects_of(out) == [] and parser.pending == b""


def test_bad_checksum_is_rejected_and_the_next_frame_arrives() -> None:
    parser = rdm.Rdm6300Parser()
    out = parser.feed(rdm.encode(UID, checksum_value=0x00) + rdm.encode(UID))
    assert [r.kind for r in rejects_of(out)] == ["checksum"]
    assert len(frames_of(out)) == 1
    assert parser.counts.bad_checksum == 1 and parser.counts.frames == 1


@pytest.mark.parametrize("cut", range(1, 14))
def test_truncated_frame_resyncs_on_the_next_stx(cut: int) -> None:
    parser = rdm.Rdm6300Parser()
    out = parser.feed(rdm.encode(UID)[:cut] + rdm.encode("0F00A1B2C3"))
    assert [r.kind for r in rejects_of(out)] == ["truncated"]
    assert [f.uid for f in frames_of(out)] == ["0F00A1B2C3"]


def test_garbage_between_frames_is_counted_in_bytes() -> None:
    parser = rdm.Rdm6300Parser()
    out = parser.feed(b"\xff\x00zz" + rdm.encode(UID) + b"\r\n" + rdm.encode(UID))
    assert len(frames_of(out)) == 2
    assert parser.counts.garbage_bytes == 6
    assert all(r.kind == "garbage" for r in rejects_of(out))


def test_flush_reports_a_pending_partial_frame() -> None:
    parser = rdm.Rdm6300Parser()
    assert parser.feed(rdm.encode(UID)[:7]) == []
    (reject,) = parser.flush()
    assert reject.kind == "truncated" and parser.pending == b""


def test_encode_rejects_bad_ids() -> None:
    with pytest.raises(FrameFormatError, match="10 hex digits"):
        rdm.encode("1A62")
    with pytest.raises(FrameFormatError, match="not hex"):
        rdm.encode("ZZ62E3086C")


def _mutations(frame: bytes) -> st.SearchStrategy[bytes]:
    """A frame with one byte replaced, cut short, or intact."""
    return st.one_of(
        st.just(frame),
        st.integers(0, len(frame) - 1).map(lambda i: frame[:i]),
        st.tuples(st.integers(0, len(frame) - 1), st.integers(0, 255)).map(
            lambda p: frame[: p[0]] + bytes([p[1]]) + frame[p[0] + 1 :]
        ),
    )


_FRAMEISH = st.tuples(st.binary(min_size=5, max_size=5), st.sampled_from(["ascii", "binary"])).flatmap(
    lambda p: _mutations(rdm.encode(p[0], p[1]))
)
_SOUP = st.lists(st.one_of(st.binary(max_size=30), _FRAMEISH), max_size=25)


def _checksum_ok(raw: bytes) -> bool:
    data = bytes.fromhex(raw[1:11].decode("ascii"))
    stored = raw[11] if len(raw) == rdm.BINARY_FRAME_LEN else int(raw[11:13], 16)
    return rdm.checksum(data) == stored


@settings(max_examples=400, deadline=None)
@given(_SOUP, st.integers(min_value=1, max_value=32))
def test_any_byte_soup_never_raises_and_never_yields_a_bad_checksum(parts: list[bytes], chunk_size: int) -> None:
    soup = b"".join(parts)
    parser = rdm.Rdm6300Parser()
    frames = 0
    for i in range(0, len(soup), chunk_size):
        for item in parser.feed(soup[i : i + chunk_size]):
            if isinstance(item, rdm.Rdm6300Frame):
                frames += 1
                assert item.raw in soup
                assert item.raw[0] == rdm.STX and item.raw[-1] == rdm.ETX
                assert _checksum_ok(item.raw)
                assert item.raw[1:11].upper() == item.uid.encode()
            else:
                assert item.kind in ("checksum", "truncated", "garbage") and item.data
        assert len(parser.pending) < rdm.ASCII_FRAME_LEN
    counts = parser.counts
    assert counts.frames == frames
    consumed = len(soup) - len(parser.pending)
    assert counts.garbage_bytes <= consumed


_NOISE = st.binary(max_size=12).map(lambda b: bytes(x for x in b if x not in b"0123456789ABCDEFabcdef\x02\x03"))


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(_NOISE, st.binary(min_size=5, max_size=5), st.sampled_from(["ascii", "binary"])), max_size=8),
    st.integers(min_value=1, max_value=20),
)
def test_every_good_frame_survives_noise_and_chunking(parts: list, chunk_size: int) -> None:
    stream = b"".join(noise + rdm.encode(data, variant) for noise, data, variant in parts)
    parser = rdm.Rdm6300Parser()
    out = []
    for i in range(0, len(stream), chunk_size):
        out += parser.feed(stream[i : i + chunk_size])
    assert [f.data for f in frames_of(out)] == [data for _, data, _ in parts]
    assert parser.counts.garbage_bytes == sum(len(noise) for noise, _, _ in parts)
