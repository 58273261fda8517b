"""Which carpet a scan's reads lie on: what the object agent solves the scan on, and so the room of the pose."""

from __future__ import annotations

from roomsense.protocol.estimators import carpet_named
from roomsense.protocol.messages import CarpetCell, TagRead


def read(reader: str, carpet: str | None, uid: str | None = None) -> TagRead:
    cell = None if carpet is None else CarpetCell(1, 1, 1, 1, carpet=carpet)
    return TagRead(reader=reader, time=1.0, cell=cell, uid=uid)


def test_most_reads_name_the_carpet() -> None:
    reads = [read("R1", "hall"), read("R2", "hall"), read("R3", "main")]
    assert carpet_named(reads, None, "main") == "hall"


def test_a_tie_keeps_the_carpet_the_object_was_on_and_no_read_keeps_it_too() -> None:
    assert carpet_named([read("R1", "hall"), read("R2", "main")], None, "main") == "main"
    assert carpet_named([read("R1", "hall"), read("R2", "lobby")], None, "main") == "hall"
    assert carpet_named([], None, "main") == "main"


def test_a_cell_without_a_carpet_lies_on_the_current_one() -> None:
    assert carpet_named([read("R1", ""), read("R2", ""), read("R3", "hall")], None, "main") == "main"


def test_a_uid_is_placed_by_the_tag_map() -> None:
    tag_map = {"E0040100": CarpetCell(1, 1, 1, 1, carpet="hall"), "E0040101": CarpetCell(1, 1, 1, 2, carpet="hall")}
    reads = [read("R1", None, "e0040100"), read("R2", None, "E0040101"), read("R3", "main"), read("R4", None, "FF")]
    assert carpet_named(reads, tag_map, "main") == "hall"
