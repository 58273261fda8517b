"""FEIG standard protocol frames, ISO host commands and the carpet tag memory layout."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roomsense.protocol.frames import feig_iso as iso
from roomsense.protocol.frames.errors import FrameFormatError
from roomsense.protocol.frames.feig import FeigFrame, FeigFrameParser, crc16_mcrf4xx, decode_frame, encode_frame
from roomsense.protocol.frames.tagmemory import decode_cell_block, encode_cell_block
from roomsense.protocol.messages import CarpetCell

UID = bytes.fromhex("E007000012345678")


def test_crc_is_crc16_mcrf4xx() -> None:
    assert crc16_mcrf4xx(b"123456789") == 0x6F91


def test_inventory_request_matches_the_bytes_feig_hosts_send() -> None:
    assert iso.inventory_request(0xFF) == bytes.fromhex("07FFB001001C56")


def test_documented_example_exchange() -> None:
    frames = [frame.hex(" ").upper() for frame in iso.example_exchange()]
    assert frames == [
        "07 FF B0 01 00 1C 56",
        "11 FF B0 00 01 03 00 E0 07 00 00 12 34 56 78 A0 B0",
        "11 FF B0 23 01 E0 07 00 00 12 34 56 78 00 01 7E 1C",
        "0D FF B0 00 01 04 00 02 01 02 0B 39 CA",
    ]
    for frame in frames:
        assert iso.__doc__ is not None and frame in iso.__doc__


def test_frame_round_trip_and_crc_residue() -> None:
    raw = encode_frame(3, 0xB0, b"\x00\x01\x02")
    assert raw[0] == len(raw) == 8
    assert crc16_mcrf4xx(raw) == 0
    assert decode_frame(raw) == FeigFrame(3, 0xB0, b"\x00\x01\x02")


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        (b"\x05\xff", "at least 5"),
        (bytes.fromhex("08FFB001001C56"), "LENGTH byte says 8"),
        (bytes.fromhex("07FFB001001C57"), "CRC16 0x571C, expected 0x561C"),
    ],
)
def test_decode_frame_names_what_is_wrong(raw: bytes, message: str) -> None:
    with pytest.raises(FrameFormatError, match=message):
        decode_frame(raw)


def test_inventory_response_round_trip() -> None:
    other = bytes.fromhex("E0040150ABCDEF01")
    raw = iso.inventory_response(0, [iso.InventoryRecord(UID), iso.InventoryRecord(other, dsfid=7)])
    records = iso.decode_inventory(decode_frame(raw))
    assert [(r.uid_hex, r.dsfid, r.tr_type) for r in records] == [
        ("E007000012345678", 0, iso.TR_TYPE_ISO15693),
        ("E0040150ABCDEF01", 7, iso.TR_TYPE_ISO15693),
    ]


def test_no_transponder_is_an_empty_inventory() -> None:
    raw = iso.inventory_response(0, [])
    assert raw[3] == iso.STATUS_NO_TRANSPONDER and len(raw) == 6
    assert iso.decode_inventory(decode_frame(raw)) == []


def test_inventory_with_wrong_record_count_is_rejected() -> None:
    raw = encode_frame(0, iso.CMD_ISO_HOST, bytes([0, 2, 3, 0]) + UID)
    with pytest.raises(FrameFormatError, match="DATA-SETS 2 needs 20 bytes"):
        iso.decode_inventory(decode_frame(raw))


def test_echoed_inventory_request_is_not_a_no_transponder_answer() -> None:
    echo = decode_frame(iso.inventory_request(0xFF))
    with pytest.raises(FrameFormatError, match="carries data"):
        iso.decode_inventory(echo)


def test_read_blocks_request_and_response() -> None:
    raw = iso.read_blocks_request(0xFF, UID, 0, 1)
    command, params = iso.decode_request(decode_frame(raw))
    assert command == iso.ISO_READ_MULTIPLE_BLOCKS
    request = iso.decode_read_blocks_params(params)
    assert (request.uid, request.first_block, request.count) == (UID, 0, 1)
    unaddressed = iso.decode_read_blocks_params(iso.decode_request(decode_frame(iso.read_blocks_request(1, None)))[1])
    assert unaddressed.uid is None
    response = iso.read_blocks_response(0, [b"\x02\x01\x02\x0b", b"\x00\x00\x00\x00"])
    assert iso.decode_read_blocks(decode_frame(response)) == [b"\x02\x01\x02\x0b", b"\x00\x00\x00\x00"]


def test_read_blocks_iso_error_is_reported() -> None:
    raw = iso.status_response(0, iso.STATUS_ISO_ERROR, b"\x0f")
    with pytest.raises(FrameFormatError, match="ISO 15693 error 0x0F"):
        iso.decode_read_blocks(decode_frame(raw))


def test_cell_block_layout() -> None:
    cell = CarpetCell(2, 1, 2, 11)
    assert encode_cell_block(cell) == bytes([2, 1, 2, 11])
    assert decode_cell_block(bytes([2, 1, 2, 11]), "main") == CarpetCell(2, 1, 2, 11, carpet="main")
    assert decode_cell_block(bytes(4)) is None
    with pytest.raises(FrameFormatError, match="zero index"):
        decode_cell_block(bytes([2, 0, 2, 11]))
    with pytest.raises(FrameFormatError, match=r"1\.\.255"):
        encode_cell_block(CarpetCell(0, 1, 1, 1))


@pytest.mark.parametrize("chunk_size", [1, 2, 7, 100])
def test_parser_finds_frames_in_chunks_after_garbage(chunk_size: int) -> None:
    stream = b"\x00\x01" + iso.inventory_response(0, [iso.InventoryRecord(UID)]) + iso.inventory_response(0, [])
    parser = FeigFrameParser(command=iso.CMD_ISO_HOST, min_length=6)
    out = []
    for i in range(0, len(stream), chunk_size):
        out += parser.feed(stream[i : i + chunk_size])
    frames = [item for item in out if isinstance(item, FeigFrame)]
    assert [frame.status for frame in frames] == [0x00, 0x01]
    assert parser.counts.garbage_bytes == 2 and parser.pending == b""


def test_parser_classifies_bad_crc_and_truncation_when_the_line_goes_quiet() -> None:
    good = iso.inventory_response(0, [iso.InventoryRecord(UID)])
    parser = FeigFrameParser(min_length=6)
    assert parser.feed(good[:-1] + bytes([good[-1] ^ 1])) == []
    assert [r.kind for r in parser.flush()] == ["checksum"]
    assert parser.feed(good[:8]) == []
    assert [r.kind for r in parser.flush()] == ["truncated"]
    assert parser.counts.bad_checksum == 1 and parser.counts.truncated == 1


def test_parser_filters_address_and_command() -> None:
    parser = FeigFrameParser(address=3, command=iso.CMD_ISO_HOST, min_length=6)
    other_reader = iso.inventory_response(4, [])
    other_command = encode_frame(3, 0x65, b"\x00")
    mine = iso.inventory_response(3, [])
    out = parser.feed(other_reader + other_command + mine)
    frames = [item for item in out if isinstance(item, FeigFrame)]
    assert frames == [FeigFrame(3, iso.CMD_ISO_HOST, b"\x01")]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=40), max_size=20))
def test_parser_never_raises_and_only_yields_frames_with_a_good_crc(chunks: list[bytes]) -> None:
    parser = FeigFrameParser()
    for chunk in chunks:
        for item in parser.feed(chunk):
            if isinstance(item, FeigFrame):
                assert decode_frame(item.encode()) == item
        assert len(parser.pending) <= 2 * 255
    parser.flush()
    assert parser.pending == b""


_NOISE = st.binary(max_size=10).map(lambda b: bytes(x % 5 for x in b))


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(_NOISE, st.integers(0, 254), st.binary(min_size=1, max_size=40)), max_size=6),
    st.integers(1, 30),
)
def test_every_good_frame_is_found_between_noise(parts: list, chunk_size: int) -> None:
    stream = b"".join(noise + encode_frame(address, 0xB0, payload) for noise, address, payload in parts)
    parser = FeigFrameParser(command=0xB0, min_length=6)
    out = []
    for i in range(0, len(stream), chunk_size):
        out += parser.feed(stream[i : i + chunk_size])
    frames = [item for item in out if isinstance(item, FeigFrame)]
    assert [(f.address, f.payload) for f in frames] == [(a, p) for _, a, p in parts]


def test_write_blocks_request_and_responses() -> None:
    raw = iso.write_blocks_request(0xFF, UID, 0, [bytes([2, 1, 2, 11])])
    assert raw[:-2].hex(" ").upper() == "16 FF B0 24 01 E0 07 00 00 12 34 56 78 00 01 04 02 01 02 0B"
    assert raw[0] == len(raw)
    command, params = iso.decode_request(decode_frame(raw))
    request = iso.decode_write_blocks_params(params)
    assert (command, request.uid, request.first_block, request.blocks) == (0x24, UID, 0, (bytes([2, 1, 2, 11]),))
    iso.check_write_response(decode_frame(iso.status_response(0, iso.STATUS_OK)))
    with pytest.raises(FrameFormatError, match="refused the write: ISO 15693 error 0x12"):
        iso.check_write_response(decode_frame(iso.status_response(0, iso.STATUS_ISO_ERROR, b"\x12\x00")))
    with pytest.raises(FrameFormatError, match="block address error at block 9"):
        iso.check_write_response(decode_frame(iso.status_response(0, iso.STATUS_ADDRESS_ERROR, b"\x09")))
    with pytest.raises(FrameFormatError, match="one size"):
        iso.write_blocks_request(0, UID, 0, [b"\x01\x02", b"\x01"])
