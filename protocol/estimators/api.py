"""The entry points the object agent calls: reads in, :class:`~roomsense.protocol.messages.Pose` out."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Literal

import numpy as np

from roomsense.protocol.deployment import Carpet, ObjectConfig
from roomsense.protocol.geometry import tag_centres
from roomsense.protocol.messages import CarpetCell, Pose, TagRead

from .batch import BatchPoses, paper_batch, rigid_batch
from .errors import UnknownEstimatorError
from .layout import CarpetInfo, carpet_info, layout_of
from .paper import solve_paper
from .reads import resolve
from .result import Estimate, NoFix
from .rigid import TOLERANCE_FACTOR, solve_rigid

Estimator = Literal["rigid", "paper"]
ESTIMATORS: tuple[str, ...] = ("rigid", "paper")


def default_tolerance(carpet: Carpet) -> float:
    """The rigid fit's residual tolerance (cm) on this carpet: 1.5x the layout's covering radius."""
    return _rigid_tolerance(carpet_info(carpet), None)


def _rigid_tolerance(info: CarpetInfo, tolerance: float | None) -> float:
    return TOLERANCE_FACTOR * info.quantization.bound if tolerance is None else tolerance


def _unknown_estimator(estimator: str) -> UnknownEstimatorError:
    return UnknownEstimatorError(f"unknown estimator {estimator!r} (known: {', '.join(ESTIMATORS)})")


def solve(
    obj: ObjectConfig,
    carpet: Carpet,
    reads: Sequence[TagRead],
    *,
    estimator: Estimator | str = "rigid",
    object_id: str | None = None,
    seq: int = 0,
    time: float | None = None,
    tag_map: Mapping[str, CarpetCell] | None = None,
    strict: bool = True,
    tolerance: float | None = None,
    hlc: str = "",
    room: str = "",
) -> Pose | NoFix:
    """Estimate a pose from one scan's reads, or say why there is none.

    ``time`` defaults to the latest read's time. Bad reads raise a
    :class:`~.errors.BadReadError` subclass, or with ``strict=False`` are dropped and
    flagged ``"bad-read:<reader>"``. "No fix" (no reads, or reads that disagree) is the
    returned :class:`NoFix`, never an exception.
    """
    layout = layout_of(obj)
    info = carpet_info(carpet)
    resolved = resolve(layout, info, reads, tag_map, strict=strict)
    sigma_q = info.quantization.sigma
    if estimator == "rigid":
        tol = _rigid_tolerance(info, tolerance)
        result = solve_rigid(layout, resolved.indices, resolved.points, sigma_q=sigma_q, tolerance=tol)
    elif estimator == "paper":
        result = solve_paper(layout, resolved.indices, resolved.points, sigma_q=sigma_q)
    else:
        raise _unknown_estimator(estimator)
    if isinstance(result, NoFix):
        return NoFix(result.reason, resolved.flags + result.flags)
    return to_pose(
        result,
        layout.reader_ids,
        estimator=estimator,
        object_id=obj.id if object_id is None else object_id,
        seq=seq,
        time=max((r.time for r in reads), default=0.0) if time is None else time,
        flags=resolved.flags,
        hlc=hlc,
        room=room,
    )


def estimate(
    obj: ObjectConfig,
    carpet: Carpet,
    reads: Sequence[TagRead],
    *,
    estimator: Estimator | str = "rigid",
    object_id: str | None = None,
    seq: int = 0,
    time: float | None = None,
    tag_map: Mapping[str, CarpetCell] | None = None,
    strict: bool = True,
    tolerance: float | None = None,
    hlc: str = "",
    room: str = "",
) -> Pose | None:
    """:func:`solve`, answering ``None`` for "no fix"."""
    result = solve(
        obj,
        carpet,
        reads,
        estimator=estimator,
        object_id=object_id,
        seq=seq,
        time=time,
        tag_map=tag_map,
        strict=strict,
        tolerance=tolerance,
        hlc=hlc,
        room=room,
    )
    return None if isinstance(result, NoFix) else result


def to_pose(
    result: Estimate,
    reader_ids: Sequence[str],
    *,
    estimator: str,
    object_id: str,
    seq: int,
    time: float,
    flags: tuple[str, ...] = (),
    hlc: str = "",
    room: str = "",
) -> Pose:
    return Pose(
        object=object_id,
        seq=seq,
        time=time,
        x=result.x,
        y=result.y,
        heading=result.heading,
        sigma_xy=result.sigma_xy,
        sigma_heading=result.sigma_heading,
        readers=tuple(reader_ids[i] for i in result.used),
        estimator=estimator,
        hlc=hlc,
        quality=flags + result.flags,
        room=room,
    )


def estimate_batch(
    obj: ObjectConfig,
    carpet: Carpet,
    points: np.ndarray,
    mask: np.ndarray,
    *,
    estimator: Estimator | str = "rigid",
    tolerance: float | None = None,
) -> BatchPoses:
    """Many scans at once: ``points`` (N, R, 2) room cm of the read tag centres, ``mask`` (N, R) read or not."""
    layout = layout_of(obj)
    info = carpet_info(carpet)
    if estimator == "rigid":
        tol = _rigid_tolerance(info, tolerance)
        return rigid_batch(layout, points, mask, sigma_q=info.quantization.sigma, tolerance=tol)
    if estimator == "paper":
        return paper_batch(layout, points, mask, sigma_q=info.quantization.sigma)
    raise _unknown_estimator(estimator)


def cell_points(carpet: Carpet, cells: np.ndarray) -> np.ndarray:
    """Room centres of cell index arrays ``(..., 4)`` (m, n, x, y), no range check: input to :func:`estimate_batch`."""
    cells = np.asarray(cells)
    centres = tag_centres(carpet, cells[..., 0], cells[..., 1], cells[..., 2], cells[..., 3])
    return carpet_info(carpet).frame.points_to_room(centres)
