"""The carpet paper's estimator (section IV.E), as published.

Readers are the paper's corners: R1 front-right, R2 back-right, R3 back-left,
R4 front-left (found from the reader offsets in the front frame, see
:mod:`.layout`); ``A`` is the object's length along its front axis, ``B`` its width.

Position:

* one, three or four reads: eq. (3), the mean of whatever answered. With three reads
  this is biased by a third of the missing corner's offset, as the paper's own
  Tables III and VI show. (The worked example prints the sum of four reads divided
  by 3; its result, (42.8, 35.6), is the mean of four, which is what is computed.)
* two diagonal reads: eq. (4) ``R1 + (R3 − R1)/2`` and eq. (5) ``R4 + (R2 − R4)/2``;
* two adjacent reads: eq. (6), ``P0 = P_x + v̂·B/2`` with ``û`` the unit vector along
  the pair, ``v̂ = R_Φ û`` and ``P_x = û·A/2``. As printed, eq. (6) has no base point;
  the text calls ``P_x`` the point of the pair's line at ``A/2``, so this
  implementation measures it from the pair's rear (R2 for R1−R2) or left (R4 for
  R1−R4) reader. ``R_Φ`` turns counter-clockwise by Φ = +90° for R1−R2 and by −90°
  for R1−R4, where the text swaps A and B ("use A instead of B"); the left pair
  R4−R3 and the back pair R2−R3 mirror them. A and B are the object's outer
  dimensions, as the paper uses them, not the reader spacing.

Heading, from the first pair that answered in this order:

* R1−R2 (eq. 7), then R4−R3: the unit vector along the side is the heading. The
  paper prints ``R3 − R4``, which points backwards for R3 back-left and R4
  front-left; R4−R3 is taken so both sides give the same heading;
* R1−R4, then R2−R3: the vector across the front or back, turned by +90°;
* R1−R3: the diagonal turned by arctan(B/A); R2−R4 turned by arctan(A/B) + π/2, the
  rotation the paper prints. The sentence naming the first pair is garbled in the
  paper ("the positions of and (R2, R3)"); rotations are chosen so that both
  diagonals give the front direction for an A x B rectangle of readers.

One read gives no heading and the flag ``"single-reader"``. The paper states no
uncertainty; the sigmas given here are nominal: the tag quantization through the
formula used plus the formula's own bias for this object's real reader offsets.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache

from .errors import LayoutError
from .layout import ReaderLayout
from .result import Estimate, NoFix

# Roles are 0..3 for R1..R4.
R1, R2, R3, R4 = 0, 1, 2, 3


@dataclass(frozen=True, slots=True)
class PairRule:
    """How one pair of corners gives a heading (and, alone, a position)."""

    head: int
    tail: int
    turn_deg: float
    """Heading = angle of (head − tail) + turn_deg."""
    along: str
    """For adjacent pairs: which dimension lies along the pair ("a" or "b"); "" for diagonals."""
    base: int
    """The reader P_x is measured from (adjacent pairs)."""
    perpendicular_deg: float
    """Rotation Φ of û towards the centre (adjacent pairs)."""


def pair_rules(a: float, b: float) -> tuple[PairRule, ...]:
    """The six corner pairs in the order the heading is taken from them."""
    return _pair_rules(a, b)


@cache
def _pair_rules(a: float, b: float) -> tuple[PairRule, ...]:
    diagonal = math.degrees(math.atan2(b, a))
    return (
        PairRule(R1, R2, 0.0, "a", R2, 90.0),
        PairRule(R4, R3, 0.0, "a", R3, -90.0),
        PairRule(R1, R4, 90.0, "b", R4, -90.0),
        PairRule(R2, R3, 90.0, "b", R3, 90.0),
        PairRule(R1, R3, diagonal, "", R3, 0.0),
        PairRule(R2, R4, math.degrees(math.atan2(a, b)) + 90.0, "", R4, 0.0),
    )


def roles_or_raise(layout: ReaderLayout) -> tuple[int, int, int, int]:
    if layout.roles is None:
        raise LayoutError(
            f"the paper estimator needs one reader per corner of {layout.object_id!r}: {layout.roles_problem}"
        )
    return layout.roles


def pair_heading(rule: PairRule, head: tuple[float, float], tail: tuple[float, float]) -> float:
    """Eq. (7) and its variants: the heading (degrees) from one pair of reads."""
    return (math.degrees(math.atan2(head[1] - tail[1], head[0] - tail[0])) + rule.turn_deg) % 360.0


def pair_position(
    rule: PairRule, head: tuple[float, float], tail: tuple[float, float], a: float, b: float
) -> tuple[float, float]:
    """Eq. (4)/(5) for diagonals, eq. (6) for adjacent pairs: the centre from one pair of reads."""
    if not rule.along:
        return tail[0] + (head[0] - tail[0]) / 2, tail[1] + (head[1] - tail[1]) / 2
    dx, dy = head[0] - tail[0], head[1] - tail[1]
    length = math.hypot(dx, dy)
    if length < 1e-12:
        return tail
    ux, uy = dx / length, dy / length
    phi = math.radians(rule.perpendicular_deg)
    vx, vy = ux * math.cos(phi) - uy * math.sin(phi), ux * math.sin(phi) + uy * math.cos(phi)
    along, across = (a, b) if rule.along == "a" else (b, a)
    base = head if rule.base == rule.head else tail
    return base[0] + ux * along / 2 + vx * across / 2, base[1] + uy * along / 2 + vy * across / 2


def solve_paper(
    layout: ReaderLayout,
    indices: Sequence[int],
    points: Sequence[tuple[float, float]],
    *,
    sigma_q: float,
) -> Estimate | NoFix:
    """The paper's estimate from reads ``points`` of readers ``indices``."""
    roles = roles_or_raise(layout)
    n = len(indices)
    if n == 0:
        return NoFix("no reads")
    by_role: dict[int, tuple[float, float]] = {}
    for index, point in zip(indices, points, strict=True):
        if index in roles:
            by_role[roles.index(index)] = point
    if len(by_role) != n:
        extra = [layout.reader_ids[i] for i in indices if i not in roles]
        raise LayoutError(f"the paper estimator uses corner readers only, not {', '.join(extra)}")
    present = frozenset(by_role)
    rules = pair_rules(layout.a, layout.b)
    heading = None
    sigma_heading = None
    pair = next((rule for rule in rules if rule.head in present and rule.tail in present), None)
    if pair is not None:
        heading = pair_heading(pair, by_role[pair.head], by_role[pair.tail])
    if n == 2 and pair is not None:
        x, y = pair_position(pair, by_role[pair.head], by_role[pair.tail], layout.a, layout.b)
    else:
        x = sum(p[0] for p in points) / n
        y = sum(p[1] for p in points) / n
    sigma_xy, sigma_heading = nominal_sigmas(layout, present, sigma_q)
    flags = ("single-reader",) if n == 1 else ()
    return Estimate(x, y, heading, sigma_xy, sigma_heading, tuple(indices), flags)


def nominal_sigmas(layout: ReaderLayout, present: frozenset[int], sigma_q: float) -> tuple[float, float | None]:
    """Quantization through the formula used, plus its bias on the object's real offsets."""
    return _nominal(layout.offsets, layout.roles, layout.a, layout.b, layout.front_deg, present, sigma_q)


@cache
def _nominal(
    offsets: tuple[tuple[float, float], ...],
    roles: tuple[int, int, int, int],
    a: float,
    b: float,
    front_deg: float,
    present: frozenset[int],
    sigma_q: float,
) -> tuple[float, float | None]:
    n = len(present)
    # Place the object at the origin with heading 0: the exact reads are the offsets
    # turned so that the front axis is the room x axis.
    turn = -math.radians(front_deg)
    c, s = math.cos(turn), math.sin(turn)
    exact = {role: _turn(offsets[roles[role]], c, s) for role in present}
    rules = pair_rules(a, b)
    pair = next((rule for rule in rules if rule.head in present and rule.tail in present), None)
    if n == 2 and pair is not None:
        bx, by = pair_position(pair, exact[pair.head], exact[pair.tail], a, b)
        spread = 1.0
    else:
        bx = sum(p[0] for p in exact.values()) / n
        by = sum(p[1] for p in exact.values()) / n
        spread = 2.0 / n
    sigma_xy = math.sqrt(spread * sigma_q**2 + bx * bx + by * by)
    if pair is None:
        return sigma_xy, None
    head, tail = exact[pair.head], exact[pair.tail]
    bias = (pair_heading(pair, head, tail) + 180.0) % 360.0 - 180.0
    length = math.hypot(head[0] - tail[0], head[1] - tail[1])
    return sigma_xy, math.hypot(math.degrees(math.sqrt(2) * sigma_q / length), bias)


def _turn(point: tuple[float, float], c: float, s: float) -> tuple[float, float]:
    return c * point[0] - s * point[1], s * point[0] + c * point[1]
