"""An object's readers as the estimators see them: offsets, the front axis, the paper's corner roles."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from roomsense.protocol.deployment import Carpet, ObjectConfig
from roomsense.protocol.geometry import CarpetFrame, Quantization, quantization

FRONT_DEG: dict[str, float] = {"+x": 0.0, "+y": 90.0, "-x": 180.0, "-y": 270.0}
"""The object-frame angle of the axis the heading points along, per ``ObjectConfig.front``."""


@dataclass(frozen=True, slots=True, eq=False)
class ReaderLayout:
    """The readers of one object.

    ``offsets`` are object-frame positions (x forward when ``front="+x"``, y left).
    ``roles`` holds the reader index of each paper corner R1..R4 (front-right,
    back-right, back-left, front-left, judged in the front frame), or is ``None``
    when the readers are not one per corner (``roles_problem`` says why).
    """

    object_id: str
    reader_ids: tuple[str, ...]
    offsets: tuple[tuple[float, float], ...]
    index: dict[str, int]
    front_deg: float
    a: float
    b: float
    roles: tuple[int, int, int, int] | None
    roles_problem: str
    offsets_array: np.ndarray

    def __len__(self) -> int:
        return len(self.reader_ids)


def _roles(obj: ObjectConfig, front_deg: float) -> tuple[tuple[int, int, int, int] | None, str]:
    cos, sin = math.cos(math.radians(front_deg)), math.sin(math.radians(front_deg))
    corners: dict[tuple[bool, bool], int] = {}
    for i, reader in enumerate(obj.readers):
        ox, oy = reader.offset
        forward = ox * cos + oy * sin
        left = -ox * sin + oy * cos
        if abs(forward) < 1e-9 or abs(left) < 1e-9:
            return None, f"reader {reader.id} at {reader.offset} is on an axis, not in a corner"
        key = (forward > 0, left > 0)
        if key in corners:
            other = obj.readers[corners[key]].id
            return None, f"readers {other} and {reader.id} are in the same corner"
        corners[key] = i
    order = ((True, False), (False, False), (False, True), (True, True))
    return tuple(corners.get(key, -1) for key in order), ""  # type: ignore[return-value]


def _build(obj: ObjectConfig) -> ReaderLayout:
    front_deg = FRONT_DEG[obj.front]
    roles, problem = _roles(obj, front_deg)
    offsets = tuple((float(r.offset[0]), float(r.offset[1])) for r in obj.readers)
    array = np.array(offsets, dtype=np.float64).reshape(-1, 2)
    array.setflags(write=False)
    return ReaderLayout(
        object_id=obj.id,
        reader_ids=tuple(r.id for r in obj.readers),
        offsets=offsets,
        index={r.id: i for i, r in enumerate(obj.readers)},
        front_deg=front_deg,
        a=float(obj.a),
        b=float(obj.b),
        roles=roles,
        roles_problem=problem,
        offsets_array=array,
    )


@dataclass(frozen=True, slots=True, eq=False)
class CarpetInfo:
    """What the estimators need of a carpet, computed once."""

    carpet: Carpet
    frame: CarpetFrame
    quantization: Quantization


# Caches keyed by identity: hashing a config struct costs more than a whole estimate.
_layouts: dict[int, tuple[ObjectConfig, ReaderLayout]] = {}
_carpets: dict[int, tuple[Carpet, CarpetInfo]] = {}
_CACHE_LIMIT = 256


def layout_of(obj: ObjectConfig) -> ReaderLayout:
    """The :class:`ReaderLayout` of an object config (cached)."""
    entry = _layouts.get(id(obj))
    if entry is not None and entry[0] is obj:
        return entry[1]
    layout = _build(obj)
    if len(_layouts) >= _CACHE_LIMIT:
        _layouts.clear()
    _layouts[id(obj)] = (obj, layout)
    return layout


def carpet_info(carpet: Carpet) -> CarpetInfo:
    """The frame and quantization of a carpet (cached)."""
    entry = _carpets.get(id(carpet))
    if entry is not None and entry[0] is carpet:
        return entry[1]
    info = CarpetInfo(carpet, CarpetFrame.of(carpet), quantization(carpet))
    if len(_carpets) >= _CACHE_LIMIT:
        _carpets.clear()
    _carpets[id(carpet)] = (carpet, info)
    return info
