"""What an estimator answers before it becomes a :class:`~roomsense.protocol.messages.Pose`."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Estimate:
    """A fix in the room frame. ``used`` are indices into the object's reader list."""

    x: float
    y: float
    heading: float | None
    sigma_xy: float
    sigma_heading: float | None
    used: tuple[int, ...]
    flags: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class NoFix:
    """No pose can be given: ``reason`` says why (no reads, or reads that disagree)."""

    reason: str
    flags: tuple[str, ...] = ()

    def __bool__(self) -> bool:
        return False
