"""Least-squares rigid fit of the object's reader offsets onto the read tag centres.

The object is a rigid body: reader i sits at ``R(θ) o_i + t`` in the room, and reads
the tag at ``p_i``. The fit (2-D Kabsch/Umeyama without scale) minimises
``Σ |R(θ) o_i + t − p_i|²``. With centred offsets ``a_i`` and points ``b_i``,
``θ = atan2(Σ a_i × b_i, Σ a_i · b_i)`` and ``t = p̄ − R(θ) ō``. Unlike the mean of the
reads (the paper's eq. 3) it stays unbiased when a corner is missing, and every pair
of readers contributes to the heading.

Rejection: a read whose residual exceeds ``tolerance`` (default 1.5x the layout's
covering radius, the farthest a correct read's tag can be from its reader, with room
for the fit's own error) is inconsistent. When the fit over all reads fails, each
read is left out in turn:

* four or more reads: the subset with the smallest residual sum whose reads all pass
  wins, and the left-out reader is flagged ``"rejected:<id>"``;
* three reads: exactly one pair must pass, else the reads disagree and there is no
  fix (two readers that agree on their distance cannot outvote a third otherwise);
* two reads that disagree on their distance give no fix: nothing says which is wrong.

One read: a rigid fit cannot place the centre without a heading. The answer is the
paper's single-reader fix (position = the read tag, heading unknown) flagged
``"single-reader"``, with ``sigma_xy`` covering the reader's distance from the centre,
so a consumer may use it as a coarse presence and still tell it apart.

Uncertainty: the per-axis read error ``s`` is the larger of the layout's quantization
sigma and the fit's residual ``sqrt(RSS / (2n − 3))``; ``sigma_xy = s·sqrt(2/n)`` is the
radial RMS error of the centre and ``sigma_heading = s / sqrt(Σ|a_i|²)`` (in degrees).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from .layout import ReaderLayout
from .result import Estimate, NoFix

TOLERANCE_FACTOR = 1.5
"""Default residual tolerance, as a multiple of the layout's covering radius."""


def fit(
    offsets: Sequence[tuple[float, float]], points: Sequence[tuple[float, float]]
) -> tuple[float, float, float, list[float], float]:
    """The rigid fit of ``offsets`` onto ``points`` (n ≥ 2): ``(θ rad, tx, ty, residuals, Σ|a|²)``."""
    n = len(points)
    oxm = sum(o[0] for o in offsets) / n
    oym = sum(o[1] for o in offsets) / n
    pxm = sum(p[0] for p in points) / n
    pym = sum(p[1] for p in points) / n
    dot = cross = spread = 0.0
    centred = []
    for (ox, oy), (px, py) in zip(offsets, points, strict=True):
        ax, ay, bx, by = ox - oxm, oy - oym, px - pxm, py - pym
        dot += ax * bx + ay * by
        cross += ax * by - ay * bx
        spread += ax * ax + ay * ay
        centred.append((ax, ay, bx, by))
    theta = math.atan2(cross, dot)
    c, s = math.cos(theta), math.sin(theta)
    residuals = [math.hypot(c * ax - s * ay - bx, s * ax + c * ay - by) for ax, ay, bx, by in centred]
    return theta, pxm - (c * oxm - s * oym), pym - (s * oxm + c * oym), residuals, spread


def solve_rigid(
    layout: ReaderLayout,
    indices: Sequence[int],
    points: Sequence[tuple[float, float]],
    *,
    sigma_q: float,
    tolerance: float,
) -> Estimate | NoFix:
    """Rigid fit with rejection for reads ``points`` of readers ``indices`` (sorted, distinct)."""
    n = len(indices)
    if n == 0:
        return NoFix("no reads")
    offsets = [layout.offsets[i] for i in indices]
    if n == 1:
        return _single(layout, indices[0], points[0], sigma_q)
    result = fit(offsets, points)
    if max(result[3]) <= tolerance:
        return _estimate(layout, indices, result, sigma_q, ())
    if n == 2:
        return NoFix(f"readers {layout.reader_ids[indices[0]]} and {layout.reader_ids[indices[1]]} disagree")
    passing: list[tuple[float, int, tuple[float, float, float, list[float], float]]] = []
    for k in range(n):
        sub = fit(offsets[:k] + offsets[k + 1 :], [*points[:k], *points[k + 1 :]])
        if max(sub[3]) <= tolerance:
            passing.append((sum(r * r for r in sub[3]), k, sub))
    names = ", ".join(layout.reader_ids[i] for i in indices)
    if not passing or (n == 3 and len(passing) > 1):
        return NoFix(f"reads of {names} disagree")
    _, k, sub = min(passing, key=lambda item: item[:2])
    kept = [*indices[:k], *indices[k + 1 :]]
    return _estimate(layout, kept, sub, sigma_q, (f"rejected:{layout.reader_ids[indices[k]]}",))


def _estimate(
    layout: ReaderLayout,
    indices: Sequence[int],
    result: tuple[float, float, float, list[float], float],
    sigma_q: float,
    flags: tuple[str, ...],
) -> Estimate:
    theta, tx, ty, residuals, spread = result
    n = len(indices)
    if spread < 1e-12:
        # Readers at one offset: no lever arm, so no heading.
        return Estimate(tx, ty, None, sigma_q * math.sqrt(2 / n), None, tuple(indices), flags)
    rss = sum(r * r for r in residuals)
    s = max(sigma_q, math.sqrt(rss / (2 * n - 3)))
    heading = (math.degrees(theta) + layout.front_deg) % 360.0
    return Estimate(
        tx,
        ty,
        heading,
        s * math.sqrt(2 / n),
        math.degrees(s / math.sqrt(spread)),
        tuple(indices),
        flags,
    )


def _single(layout: ReaderLayout, index: int, point: tuple[float, float], sigma_q: float) -> Estimate:
    ox, oy = layout.offsets[index]
    sigma = math.sqrt(ox * ox + oy * oy + 2 * sigma_q * sigma_q)
    return Estimate(point[0], point[1], None, sigma, None, (index,), ("single-reader",))
