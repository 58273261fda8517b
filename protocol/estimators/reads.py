"""Turn a scan's :class:`~roomsense.protocol.messages.TagRead` list into room points per reader."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from roomsense.protocol.geometry import CellOutOfRange, check_cell, tag_centre
from roomsense.protocol.messages import CarpetCell, TagRead

from .errors import BadCellError, BadReadError, DuplicateReadError, UnknownReaderError, UnknownTagError
from .layout import CarpetInfo, ReaderLayout


@dataclass(frozen=True, slots=True)
class ResolvedReads:
    """Reads sorted by reader index: ``indices[i]`` read the tag centred at ``points[i]`` (room cm)."""

    indices: tuple[int, ...]
    points: tuple[tuple[float, float], ...]
    flags: tuple[str, ...]


def resolve(
    layout: ReaderLayout,
    info: CarpetInfo,
    reads: Sequence[TagRead],
    tag_map: Mapping[str, CarpetCell] | None = None,
    *,
    strict: bool = True,
) -> ResolvedReads:
    """Validate each read and place its tag in the room.

    A read carries a carpet cell, or a UID resolved through ``tag_map``
    (UID → cell, as :meth:`Deployment.tag_map` builds it). With ``strict`` a bad
    read raises a :class:`BadReadError` subclass naming the reader; otherwise it is
    dropped and the answer carries the flag ``"bad-read:<reader>"``, so the other
    readers still give a pose. A cell without a tag in the layout is used and flagged
    ``"untagged-cell"``.
    """
    carpet = info.carpet
    frame = info.frame
    found: dict[int, tuple[float, float]] = {}
    flags: list[str] = []
    for read in reads:
        try:
            index = layout.index.get(read.reader)
            if index is None:
                known = ", ".join(layout.reader_ids)
                raise UnknownReaderError(read.reader, f"object {layout.object_id!r} has no such reader (has: {known})")
            if index in found:
                raise DuplicateReadError(read.reader, "answered twice in one scan")
            cell = read.cell if read.cell is not None else _lookup(read, tag_map)
            if cell.carpet and cell.carpet != carpet.id:
                raise BadCellError(read.reader, f"tag lies on carpet {cell.carpet!r}, the object is on {carpet.id!r}")
            try:
                tagged = check_cell(carpet, cell.m, cell.n, cell.x, cell.y)
            except CellOutOfRange as exc:
                raise BadCellError(read.reader, f"cell ({cell.m}, {cell.n}, {cell.x}, {cell.y}): {exc}") from None
        except BadReadError as exc:
            if strict:
                raise
            flags.append(f"bad-read:{exc.reader}")
            continue
        if not tagged and "untagged-cell" not in flags:
            flags.append("untagged-cell")
        found[index] = frame.to_room(*tag_centre(carpet, cell.m, cell.n, cell.x, cell.y))
    order = sorted(found)
    return ResolvedReads(tuple(order), tuple(found[i] for i in order), tuple(flags))


def _lookup(read: TagRead, tag_map: Mapping[str, CarpetCell] | None) -> CarpetCell:
    if read.uid is None:
        raise BadReadError(read.reader, "the read carries neither a carpet cell nor a tag UID")
    if tag_map is None:
        raise UnknownTagError(read.reader, f"UID {read.uid} needs a tag map, none given")
    cell = tag_map.get(read.uid.upper())
    if cell is None:
        raise UnknownTagError(read.reader, f"UID {read.uid} is not in the tag map ({len(tag_map)} tags)")
    return cell


def carpet_named(reads: Sequence[TagRead], tag_map: Mapping[str, CarpetCell] | None, default: str) -> str:
    """The carpet most of a scan's reads lie on: each read's cell names it, or the tag map's cell for its UID.

    A cell that names no carpet lies on ``default`` (the carpet the object was on); a tie keeps ``default``
    when it is among the most named, else the first of them in read order. No read: ``default``.
    """
    counts: dict[str, int] = {}
    for read in reads:
        cell = read.cell
        if cell is None and read.uid is not None and tag_map is not None:
            cell = tag_map.get(read.uid.upper())
        if cell is None:
            continue
        name = cell.carpet or default
        counts[name] = counts.get(name, 0) + 1
    if not counts:
        return default
    most = max(counts.values())
    if counts.get(default) == most:
        return default
    return next(name for name, count in counts.items() if count == most)
