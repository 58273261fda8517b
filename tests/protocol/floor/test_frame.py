"""The master circuit's frame: tag, no tag, error code, and every way a reply can be garbled."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from roomsense.protocol.floor.frame import (
    ErrorCode,
    MasterFrameError,
    TileReading,
    decode_reply,
    encode_reply,
    encode_request,
    normalize_tag,
    rdm6300_frame,
    tag_checksum,
)

TAG = "0A00B1C2D3"


def test_tag_frame_is_the_rdm6300_body_behind_the_tile_echo() -> None:
    frame = encode_reply(TileReading(7, tag=TAG))
    assert len(frame) == 13
    assert frame[0] == 7
    assert frame[1:] == rdm6300_frame(TAG)[1:-1]
    assert rdm6300_frame(TAG) == b"\x02" + TAG.encode() + b"AA\x03"
    assert tag_checksum(TAG) == 0x0A ^ 0x00 ^ 0xB1 ^ 0xC2 ^ 0xD3
    assert decode_reply(frame, tile=7) == TileReading(7, tag=TAG)


def test_no_tag_is_zeros_and_error_is_marker_plus_code() -> None:
    assert encode_reply(TileReading(3)) == b"\x03" + bytes(12)
    assert decode_reply(b"\x03" + bytes(12), tile=3).is_empty
    error = encode_reply(TileReading(3, error=ErrorCode.NO_ACK))
    assert error == b"\x03\xff\x01" + bytes(10)
    assert decode_reply(error, tile=3) == TileReading(3, error=ErrorCode.NO_ACK)


def test_request_is_one_address_byte() -> None:
    assert encode_request(12) == b"\x0c"
    with pytest.raises(ValueError, match=r"1\.\.255"):
        encode_request(0)


def test_wider_payload_pads_with_zeros() -> None:
    frame = encode_reply(TileReading(2, tag=TAG), w=16)
    assert frame.endswith(b"\x00\x00\x00") and len(frame) == 16
    assert decode_reply(frame, tile=2, w=16).tag == TAG


def test_narrower_than_thirteen_bytes_is_rejected() -> None:
    with pytest.raises(MasterFrameError, match="W=12"):
        encode_reply(TileReading(1), w=12)


@pytest.mark.parametrize(
    ("frame", "offset", "message"),
    [
        (b"\x04" + bytes(12), 0, "tile echo 4"),
        (b"\x03" + b"0A00B1C2D3AB", 11, "checksum"),
        (b"\x03" + b"0A00B1CZD3AA", 8, "not an ASCII hex"),
        (b"\x03\xff\x09" + bytes(10), 2, "unknown error code"),
        (b"\x03\xff\x80" + bytes(10), 2, "unknown error code"),
        (b"\x03\xff\x01" + bytes(9) + b"\x01", 12, "padding"),
        (b"\x03" + bytes(5), -1, "expected 13 bytes"),
    ],
)
def test_garbled_replies_name_the_bad_byte(frame: bytes, offset: int, message: str) -> None:
    with pytest.raises(MasterFrameError, match=message) as info:
        decode_reply(frame, tile=3)
    assert info.value.offset == offset
    assert info.value.frame == frame


def test_pc_side_codes_never_go_on_the_wire() -> None:
    with pytest.raises(ValueError, match="PC's own"):
        encode_reply(TileReading(1, error=ErrorCode.TIMEOUT))


def test_tag_ids_are_normalised_and_checked() -> None:
    assert normalize_tag(" 0a00b1c2d3 ") == TAG
    with pytest.raises(ValueError, match="10 hex digits"):
        normalize_tag("0A00B1C2")


readings = st.builds(
    TileReading,
    tile=st.integers(1, 255),
    tag=st.one_of(st.none(), st.text("0123456789ABCDEF", min_size=10, max_size=10)),
)


@given(readings, st.integers(13, 32))
def test_every_reading_round_trips(reading: TileReading, w: int) -> None:
    assert decode_reply(encode_reply(reading, w), tile=reading.tile, w=w) == reading


@given(
    st.integers(1, 255), st.text("0123456789ABCDEF", min_size=10, max_size=10), st.integers(0, 12), st.integers(0, 7)
)
def test_a_flipped_bit_is_never_read_as_another_tag(tile: int, tag: str, offset: int, bit: int) -> None:
    """One flipped bit is caught by the echo, the hex test or the checksum — or leaves the same reading."""
    corrupt = bytearray(encode_reply(TileReading(tile, tag=tag)))
    corrupt[offset] ^= 1 << bit
    try:
        reading = decode_reply(bytes(corrupt), tile=tile)
    except MasterFrameError:
        return
    # Only a case flip of a hex letter (a-f vs A-F) survives: same ID.
    assert reading.tag == tag
