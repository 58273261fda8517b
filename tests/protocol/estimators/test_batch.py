"""The vectorized estimators answer exactly what the per-scan ones answer, row by row."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roomsense.protocol.deployment import ObjectConfig, ReaderConfig
from roomsense.protocol.estimators import (
    FIX,
    NO_FIX,
    SINGLE,
    BadBatchError,
    LayoutError,
    NoFix,
    cell_points,
    default_tolerance,
    estimate,
    estimate_batch,
    layout_of,
)
from roomsense.protocol.estimators.paper import solve_paper
from roomsense.protocol.estimators.rigid import solve_rigid
from roomsense.protocol.geometry import quantization
from roomsense.protocol.messages import CarpetCell, TagRead

from ..conftest import CARPET, STAND

Q = quantization(CARPET)


def noisy_scans(rows: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Reader positions with quantization-sized noise, some gross outliers and random missing readers."""
    rng = np.random.default_rng(seed)
    layout = layout_of(STAND)
    poses = np.column_stack([rng.uniform(40, 260, rows), rng.uniform(40, 140, rows), rng.uniform(0, 360, rows)])
    theta = np.radians(poses[:, 2])[:, None]
    ox, oy = layout.offsets_array[:, 0], layout.offsets_array[:, 1]
    points = np.stack(
        [
            poses[:, 0:1] + np.cos(theta) * ox - np.sin(theta) * oy,
            poses[:, 1:2] + np.sin(theta) * ox + np.cos(theta) * oy,
        ],
        axis=-1,
    )
    points += rng.uniform(-5, 5, points.shape)
    outliers = rng.random(points.shape[:2]) < 0.08
    points[outliers] += rng.uniform(-120, 120, (int(outliers.sum()), 2))
    mask = rng.random(points.shape[:2]) < 0.8
    return points, mask


def same(a: float | None, b: float) -> bool:
    if a is None:
        return bool(np.isnan(b))
    return math.isclose(a, float(b), rel_tol=1e-9, abs_tol=1e-9)


@pytest.mark.parametrize("estimator", ["rigid", "paper"])
def test_batch_equals_per_scan(estimator: str) -> None:
    points, mask = noisy_scans(3000, seed=11)
    layout = layout_of(STAND)
    tolerance = default_tolerance(CARPET)
    batch = estimate_batch(STAND, CARPET, points, mask, estimator=estimator)
    statuses = set()
    for row in range(len(points)):
        indices = tuple(int(i) for i in np.nonzero(mask[row])[0])
        chosen = [tuple(points[row, i]) for i in indices]
        if estimator == "rigid":
            result = solve_rigid(layout, indices, chosen, sigma_q=Q.sigma, tolerance=tolerance)
        else:
            result = solve_paper(layout, indices, chosen, sigma_q=Q.sigma)
        status = int(batch.status[row])
        statuses.add(status)
        if isinstance(result, NoFix):
            assert status == NO_FIX, row
            assert np.isnan(batch.x[row]) and np.isnan(batch.heading[row])
            continue
        assert status == (SINGLE if "single-reader" in result.flags else FIX), row
        assert same(result.x, batch.x[row]) and same(result.y, batch.y[row]), row
        assert same(result.heading, batch.heading[row]), row
        assert same(result.sigma_xy, batch.sigma_xy[row]), row
        assert same(result.sigma_heading, batch.sigma_heading[row]), row
        assert tuple(int(i) for i in np.nonzero(batch.used[row])[0]) == result.used, row
        rejected = [f for f in result.flags if f.startswith("rejected:")]
        expected = layout.index[rejected[0].split(":")[1]] if rejected else -1
        assert batch.rejected[row] == expected, row
    # The inputs exercised every kind of answer.
    assert statuses == {NO_FIX, FIX, SINGLE}
    if estimator == "rigid":
        assert (batch.rejected >= 0).sum() > 100


def test_batch_from_cells_equals_the_object_agents_call() -> None:
    rng = np.random.default_rng(3)
    cells = np.column_stack(
        [rng.integers(1, 6, 400), rng.integers(1, 4, 400), rng.integers(1, 8, 400), rng.integers(1, 12, 400)]
    ).reshape(100, 4, 4)
    mask = rng.random((100, 4)) < 0.9
    batch = estimate_batch(STAND, CARPET, cell_points(CARPET, cells), mask, estimator="paper")
    for row in range(100):
        reads = [
            TagRead(reader=f"R{i + 1}", time=0.0, cell=CarpetCell(*(int(v) for v in cells[row, i])))
            for i in range(4)
            if mask[row, i]
        ]
        pose = estimate(STAND, CARPET, reads, estimator="paper")
        if pose is None:
            assert batch.status[row] == NO_FIX
            continue
        assert (pose.x, pose.y) == pytest.approx((batch.x[row], batch.y[row]), abs=1e-9)


def test_batch_rejects_bad_shapes_and_non_finite_reads() -> None:
    points, mask = noisy_scans(10, seed=1)
    with pytest.raises(BadBatchError, match=r"shape \(N, 4, 2\)"):
        estimate_batch(STAND, CARPET, points[:, :3], mask[:, :3])
    with pytest.raises(BadBatchError, match=r"mask must have shape \(10, 4\)"):
        estimate_batch(STAND, CARPET, points, mask[:, :3])
    points[2, 1] = np.nan
    mask[2, 1] = True
    with pytest.raises(BadBatchError, match=r"points\[2, 1\] is not finite"):
        estimate_batch(STAND, CARPET, points, mask)
    mask[2, 1] = False  # a reader that did not read may hold anything
    answers = estimate_batch(STAND, CARPET, points, mask)
    assert len(answers) == 10 and not np.isnan(answers.x[mask.sum(axis=1) > 0]).all()


def test_paper_batch_needs_corner_readers() -> None:
    odd = ObjectConfig(id="odd", a=30.0, b=30.0, readers=(ReaderConfig(id="A", offset=(0.0, 5.0)),))
    with pytest.raises(LayoutError):
        estimate_batch(odd, CARPET, np.zeros((2, 1, 2)), np.ones((2, 1), dtype=bool), estimator="paper")
