"""Physics of a reader antenna over an RFID carpet.

An antenna at a point reads the tag whose centre is nearest, if that centre lies
within the read radius. Over an untagged checkerboard cell this is one of the four
tagged neighbours (the cell itself holds nothing to read); near a pad edge, where
the checkerboard meets itself and two untagged cells touch, it can be nothing. The
paper tuned its readers' height so that they "detect the tags even if they are not
located directly under the readers", and most of its positions had all four reads:
reading only the cell beneath would fail over every other cell.

On top of that geometry, per read:

* ``miss``: the reader answers nothing (collision, detuning);
* ``wrong``: a wrong-ID read, a tag drawn uniformly from the whole carpet;
* ``neighbour``: when a second tag is also inside the read radius, the reader
  answers with it instead of the nearest (the paper's "responses from several
  neighbouring tags"). A tag beyond the radius is never read, so a reader with one
  tag in range always answers that tag. (At 7 cm about 58 % of antenna positions
  have a second tag in range. The stricter reading, the second-nearest tag even
  beyond the radius, shifts the rigid fit's sweep means by under 0.1 cm and 0.1°.)

Lookups go through a bucket grid in the carpet frame: each bucket lists the tags
that can be within the radius of any point of it, so a query tests a handful of
candidates. :meth:`CarpetPhysics.read_many` is vectorized over any number of
antenna points; :meth:`CarpetPhysics.read_one` is the same rule for one point in
plain Python (cheap enough to call per reader per scan).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from roomsense.agents.runtime import SimulationError
from roomsense.protocol.deployment import Carpet, MotionConfig, ObjectConfig
from roomsense.protocol.estimators import ESTIMATORS, NO_FIX, SINGLE, BatchPoses, estimate_batch, layout_of
from roomsense.protocol.geometry import CarpetFrame, TagTable, tag_table

BUCKET_CM = 4.0


@dataclass(frozen=True, slots=True)
class ReadPhysics:
    """Read radius (cm) and per-read probabilities of a miss, a neighbour's read and a wrong-ID read."""

    radius_cm: float = 7.0
    miss: float = 0.05
    neighbour: float = 0.05
    wrong: float = 0.0

    def __post_init__(self) -> None:
        if not self.radius_cm > 0:
            raise SimulationError(f"read radius must be > 0 cm, got {self.radius_cm}")
        for name in ("miss", "neighbour", "wrong"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise SimulationError(f"{name} probability must be in [0, 1], got {value}")

    @classmethod
    def of(cls, motion: MotionConfig) -> ReadPhysics:
        return cls(radius_cm=motion.radius_cm, miss=motion.miss, neighbour=motion.neighbour, wrong=motion.wrong)


class CarpetPhysics:
    """Which tag (index into :attr:`tags`) an antenna reads; -1 for no read."""

    def __init__(self, carpet: Carpet, physics: ReadPhysics) -> None:
        self.carpet = carpet
        self.physics = physics
        self.frame = CarpetFrame.of(carpet)
        self.tags: TagTable = tag_table(carpet)
        if not len(self.tags):
            raise SimulationError(f"carpet {carpet.id!r} has no tagged cells")
        radius = physics.radius_cm
        self._x0 = -radius
        self._y0 = -radius
        self._nx = math.ceil((carpet.width + 2 * radius) / BUCKET_CM)
        self._ny = math.ceil((carpet.height + 2 * radius) / BUCKET_CM)
        centres = self.tags.carpet_xy
        candidates = self._bucket_candidates(centres, radius + BUCKET_CM * math.sqrt(0.5))
        self._candidates = candidates
        self._lists = [row[row >= 0].tolist() for row in candidates]
        padded = np.vstack([centres, [[np.inf, np.inf]]])
        self._padded = padded
        self._centres = [(float(x), float(y)) for x, y in centres]

    def _bucket_candidates(self, centres: np.ndarray, reach: float) -> np.ndarray:
        """Per bucket, the tags within ``reach`` of its centre, padded with -1: shape (buckets, most)."""
        span = math.ceil(reach / BUCKET_CM) + 1
        steps = np.arange(-span, span + 1)
        dx, dy = (grid.ravel() for grid in np.meshgrid(steps, steps, indexing="ij"))
        home_x = np.floor((centres[:, 0] - self._x0) / BUCKET_CM).astype(np.int64)
        home_y = np.floor((centres[:, 1] - self._y0) / BUCKET_CM).astype(np.int64)
        ix = home_x[:, None] + dx[None, :]
        iy = home_y[:, None] + dy[None, :]
        bx = self._x0 + (ix + 0.5) * BUCKET_CM
        by = self._y0 + (iy + 0.5) * BUCKET_CM
        near = np.hypot(bx - centres[:, 0:1], by - centres[:, 1:2]) <= reach
        near &= (ix >= 0) & (ix < self._nx) & (iy >= 0) & (iy < self._ny)
        tag = np.broadcast_to(np.arange(len(centres))[:, None], ix.shape)[near]
        bucket = (ix * self._ny + iy)[near]
        order = np.lexsort((tag, bucket))
        tag, bucket = tag[order], bucket[order]
        counts = np.bincount(bucket, minlength=self._nx * self._ny)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        rank = np.arange(len(bucket)) - first[bucket]
        candidates = np.full((self._nx * self._ny, max(1, int(counts.max(initial=0)))), -1, dtype=np.int64)
        candidates[bucket, rank] = tag
        return candidates

    # ------------------------------------------------------------ geometry only

    def _bucket(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        ix = np.floor((px - self._x0) / BUCKET_CM).astype(np.int64)
        iy = np.floor((py - self._y0) / BUCKET_CM).astype(np.int64)
        inside = (ix >= 0) & (ix < self._nx) & (iy >= 0) & (iy < self._ny)
        return np.where(inside, ix * self._ny + iy, -1)

    def in_range(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For room points ``(..., 2)``: the nearest and second-nearest tag within the radius (-1 if none)."""
        points = np.asarray(points, dtype=np.float64)
        shape = points.shape[:-1]
        local = self.frame.points_to_carpet(points.reshape(-1, 2))
        bucket = self._bucket(local[:, 0], local[:, 1])
        cand = np.where(bucket[:, None] >= 0, self._candidates[np.maximum(bucket, 0)], -1)
        xy = self._padded[cand]  # index -1 picks the padding row at infinity
        d2 = (xy[..., 0] - local[:, 0:1]) ** 2 + (xy[..., 1] - local[:, 1:2]) ** 2
        r2 = self.physics.radius_cm**2
        # The two nearest candidates; -1 (no candidate) indexes the padding row at infinity.
        two = np.argpartition(d2, 1, axis=1)[:, :2] if d2.shape[1] >= 2 else np.zeros((len(d2), 1), dtype=np.int64)
        rows = np.arange(len(d2))[:, None]
        d_two = d2[rows, two]
        order = np.argsort(d_two, axis=1)
        two = np.take_along_axis(two, order, axis=1)
        d_two = np.take_along_axis(d_two, order, axis=1)
        tags = np.where(d_two <= r2, cand[rows, two], -1)
        first = tags[:, 0]
        second = tags[:, 1] if tags.shape[1] > 1 else np.full(len(tags), -1)
        return first.reshape(shape), second.reshape(shape)

    # ------------------------------------------------------------ with noise

    def read_many(self, points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Tag index read by an antenna at each room point ``(..., 2)``; -1 where nothing is read."""
        first, second = self.in_range(points)
        p = self.physics
        draws = rng.random((3, *first.shape))
        random_tag = rng.integers(0, len(self.tags), size=first.shape)
        read = np.where((second >= 0) & (draws[2] < p.neighbour), second, first)
        read = np.where((first >= 0) & (draws[1] < p.wrong), random_tag, read)
        return np.where((first >= 0) & (draws[0] >= p.miss), read, -1)

    def read_one(self, x: float, y: float, rng: np.random.Generator) -> int:
        """:meth:`read_many` for one room point, in plain Python."""
        f = self.frame
        dx, dy = x - f.origin_x, y - f.origin_y
        px, py = f.cos * dx + f.sin * dy, -f.sin * dx + f.cos * dy
        ix = math.floor((px - self._x0) / BUCKET_CM)
        iy = math.floor((py - self._y0) / BUCKET_CM)
        if not (0 <= ix < self._nx and 0 <= iy < self._ny):
            return -1
        r2 = self.physics.radius_cm**2
        best = second = -1
        best_d = second_d = math.inf
        for tag in self._lists[ix * self._ny + iy]:
            cx, cy = self._centres[tag]
            d = (cx - px) ** 2 + (cy - py) ** 2
            if d < best_d:
                second, second_d = best, best_d
                best, best_d = tag, d
            elif d < second_d:
                second, second_d = tag, d
        if best_d > r2:
            return -1
        p = self.physics
        if rng.random() < p.miss:
            return -1
        if p.wrong and rng.random() < p.wrong:
            return int(rng.integers(0, len(self.tags)))
        if second_d <= r2 and p.neighbour and rng.random() < p.neighbour:
            return second
        return best


# ---------------------------------------------------------------- poses and antennas


def reader_points(offsets: np.ndarray, poses: np.ndarray, front_deg: float = 0.0) -> np.ndarray:
    """Room positions ``(N, R, 2)`` of readers at object-frame ``offsets`` (R, 2) for poses (N, 3): x, y, heading."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    theta = np.radians(poses[:, 2] - front_deg)
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    ox, oy = offsets[:, 0][None, :], offsets[:, 1][None, :]
    return np.stack([poses[:, 0:1] + c * ox - s * oy, poses[:, 1:2] + s * ox + c * oy], axis=-1)


def random_poses(carpet: Carpet, length: float, width: float, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` poses (room x, y, heading) uniform over the carpet, heading uniform in [0, 360).

    The object's footprint, ``length`` along its heading by ``width`` across, stays on
    the carpet: the centre is drawn inside the carpet shrunk by the footprint's
    half-extents at that heading.
    """
    frame = CarpetFrame.of(carpet)
    local = rng.uniform(0.0, 360.0, size=count)
    phi = np.radians(local)
    ex = np.abs(length / 2 * np.cos(phi)) + np.abs(width / 2 * np.sin(phi))
    ey = np.abs(length / 2 * np.sin(phi)) + np.abs(width / 2 * np.cos(phi))
    if (2 * ex > carpet.width).any() or (2 * ey > carpet.height).any():
        raise SimulationError(f"a {length} x {width} cm footprint does not fit carpet {carpet.id!r} at every heading")
    x = ex + rng.random(count) * (carpet.width - 2 * ex)
    y = ey + rng.random(count) * (carpet.height - 2 * ey)
    room = frame.points_to_room(np.stack([x, y], axis=-1))
    heading = (local + frame.rotation_deg) % 360.0
    return np.column_stack([room, heading])


# ---------------------------------------------------------------- sweeps


def simulate_scans(
    physics: CarpetPhysics,
    offsets: np.ndarray,
    poses: np.ndarray,
    rng: np.random.Generator,
    front_deg: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One scan per pose: ``(tags (N, R) index or -1, points (N, R, 2) room centres, mask (N, R))``."""
    antennas = reader_points(offsets, poses, front_deg)
    tags = physics.read_many(antennas, rng)
    mask = tags >= 0
    points = physics.tags.room_xy[np.maximum(tags, 0)]
    return tags, np.where(mask[..., None], points, np.nan), mask


def pose_errors(poses: np.ndarray, x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error (cm) and absolute heading error (degrees, wrapped) per pose; NaN where not estimated."""
    position = np.hypot(x - poses[:, 0], y - poses[:, 1])
    turn = np.abs((heading - poses[:, 2] + 180.0) % 360.0 - 180.0)
    return position, turn


def _stats(values: np.ndarray) -> tuple[float, float, float]:
    if not values.size:
        return math.nan, math.nan, math.nan
    return float(values.mean()), float(values.std()), float(np.percentile(values, 95))


def summarize(poses: np.ndarray, answers: BatchPoses, n_reads: np.ndarray) -> dict[str, Any]:
    """Error statistics of one estimator's answers to scans of known ``poses``.

    Position errors count every fix (single-reader fixes included); heading errors
    count the fixes that have a heading. "No fix" answers are counted, not dropped
    silently: ``fix_rate`` is fixes / scans. ``by_readers`` splits by how many
    readers read a tag in the scan.
    """
    position, heading = pose_errors(poses, answers.x, answers.y, answers.heading)
    fixed = answers.status != NO_FIX
    headed = fixed & np.isfinite(answers.heading)
    p_mean, p_sd, p_95 = _stats(position[fixed])
    h_mean, h_sd, h_95 = _stats(heading[headed])
    total = len(poses)
    by_readers: dict[str, Any] = {}
    for count in range(int(n_reads.max(initial=0)) + 1):
        rows = n_reads == count
        if not rows.any():
            continue
        fixed_k, headed_k = fixed & rows, headed & rows
        by_readers[str(count)] = {
            "scans": int(rows.sum()),
            "share": float(rows.mean()),
            "fix_rate": float(fixed_k.sum() / rows.sum()),
            "position_mean_cm": float(position[fixed_k].mean()) if fixed_k.any() else None,
            "heading_mean_deg": float(heading[headed_k].mean()) if headed_k.any() else None,
        }
    return {
        "scans": total,
        "position_mean_cm": p_mean,
        "position_sd_cm": p_sd,
        "position_p95_cm": p_95,
        "heading_mean_deg": h_mean,
        "heading_sd_deg": h_sd,
        "heading_p95_deg": h_95,
        "fix_rate": float(fixed.sum() / total) if total else math.nan,
        "no_fix": int((~fixed).sum()),
        "single_reader": int((answers.status == SINGLE).sum()),
        "rejected": int((answers.rejected >= 0).sum()),
        "by_readers": by_readers,
    }


def evaluate(
    obj: ObjectConfig,
    carpet: Carpet,
    physics: CarpetPhysics,
    poses: np.ndarray,
    rng: np.random.Generator,
    estimators: tuple[str, ...] = ESTIMATORS,
) -> dict[str, dict[str, Any]]:
    """Scan every pose once through the physics and summarize each estimator's answers, side by side."""
    layout = layout_of(obj)
    _, points, mask = simulate_scans(physics, layout.offsets_array, poses, rng, layout.front_deg)
    n_reads = mask.sum(axis=1)
    return {
        name: summarize(poses, estimate_batch(obj, carpet, points, mask, estimator=name), n_reads)
        for name in estimators
    }


def random_sweep(
    obj: ObjectConfig, carpet: Carpet, physics: ReadPhysics, *, poses: int = 10_000, seed: int = 0
) -> dict[str, dict[str, Any]]:
    """:func:`evaluate` over ``poses`` random poses whose footprint stays on the carpet (seeded)."""
    rng = np.random.default_rng(seed)
    drawn = random_poses(carpet, obj.a, obj.b, poses, rng)
    return evaluate(obj, carpet, CarpetPhysics(carpet, physics), drawn, rng)


def replay(
    obj: ObjectConfig,
    carpet: Carpet,
    physics: ReadPhysics,
    stops: np.ndarray,
    *,
    repeats: int = 100,
    seed: int = 0,
) -> dict[str, dict[str, Any]]:
    """:func:`evaluate` at fixed true poses ``stops`` (K, 3), each scanned ``repeats`` times (seeded)."""
    rng = np.random.default_rng(seed)
    poses = np.repeat(np.asarray(stops, dtype=np.float64).reshape(-1, 3), repeats, axis=0)
    return evaluate(obj, carpet, CarpetPhysics(carpet, physics), poses, rng)
