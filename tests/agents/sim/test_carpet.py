"""Carpet physics: nearest tag within the radius, misses, neighbours, wrong IDs, seeding, random poses."""

from __future__ import annotations

import math
from pathlib import Path

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roomsense.agents.runtime import SimulationError, load_deployment
from roomsense.agents.runtime.errors import AgentError
from roomsense.agents.sim.carpet import (
    CarpetPhysics,
    ReadPhysics,
    random_poses,
    random_sweep,
    reader_points,
    replay,
    simulate_scans,
)
from roomsense.agents.sim.motion import TEST2
from roomsense.protocol.estimators import estimate_batch, layout_of
from roomsense.protocol.geometry import CarpetFrame, nearest_tag

ROOT = Path(__file__).resolve().parents[3]
DEPLOYMENT = load_deployment(ROOT / "deployments" / "smart-room")
CARPET = DEPLOYMENT.carpet()
STAND = DEPLOYMENT.object("stand")
NOISELESS = ReadPhysics(radius_cm=7.0, miss=0.0, neighbour=0.0, wrong=0.0)
CLEAN = CarpetPhysics(CARPET, NOISELESS)


def brute_force(points: np.ndarray, physics: CarpetPhysics) -> tuple[np.ndarray, np.ndarray]:
    table = physics.tags.room_xy
    d = np.sqrt(((points[:, None, :] - table[None]) ** 2).sum(axis=2))
    order = np.argsort(d, axis=1)
    nearest = np.where(d[np.arange(len(d)), order[:, 0]] <= physics.physics.radius_cm, order[:, 0], -1)
    second = np.where(d[np.arange(len(d)), order[:, 1]] <= physics.physics.radius_cm, order[:, 1], -1)
    return nearest, second


@pytest.mark.parametrize("radius", [3.0, 7.0, 12.0])
def test_antenna_reads_the_nearest_tag_within_the_radius(radius: float) -> None:
    physics = CarpetPhysics(CARPET, ReadPhysics(radius_cm=radius, miss=0.0, neighbour=0.0))
    rng = np.random.default_rng(5)
    points = np.column_stack([rng.uniform(-15, 315, 3000), rng.uniform(-15, 195, 3000)])
    nearest, second = brute_force(points, physics)
    first, runner_up = physics.in_range(points)
    assert np.array_equal(first, nearest)
    assert np.array_equal(runner_up, second)
    assert np.array_equal(physics.read_many(points, rng), nearest)
    assert [physics.read_one(x, y, rng) for x, y in points] == nearest.tolist()
    if radius == 7.0:
        on = (points[:, 0] > 0) & (points[:, 0] < 300) & (points[:, 1] > 0) & (points[:, 1] < 180)
        assert (nearest[on] >= 0).mean() > 0.95  # the checkerboard covers the carpet at 7 cm, bar pad seams


def test_nearest_tag_agrees_with_the_protocol_geometry() -> None:
    physics = CarpetPhysics(CARPET, ReadPhysics(radius_cm=50.0, miss=0.0, neighbour=0.0))
    rng = np.random.default_rng(8)
    for x, y in np.column_stack([rng.uniform(0, 300, 200), rng.uniform(0, 180, 200)]):
        cell, _ = nearest_tag(CARPET, x, y)
        index = physics.read_one(x, y, rng)
        assert physics.tags.cell(index, carpet="main") == cell


def test_rotated_carpet_physics_works_in_room_coordinates() -> None:
    carpet = msgspec.structs.replace(CARPET, origin=(500.0, -20.0), axis=(0.0, 1.0))
    physics = CarpetPhysics(carpet, NOISELESS)
    frame = CarpetFrame.of(carpet)
    x, y = frame.to_room(12.75, 8.25)  # the centre of tag (1, 1, 2, 2)
    index = physics.read_one(x, y, np.random.default_rng(0))
    assert tuple(int(v) for v in physics.tags.cells[index]) == (1, 1, 2, 2)
    assert physics.read_one(0.0, 0.0, np.random.default_rng(0)) == -1  # off the carpet


def test_miss_neighbour_and_wrong_rates() -> None:
    rng = np.random.default_rng(21)
    points = np.column_stack([rng.uniform(10, 290, 40000), rng.uniform(10, 170, 40000)])
    clean = CarpetPhysics(CARPET, NOISELESS)
    first, second = clean.in_range(points)
    noisy = CarpetPhysics(CARPET, ReadPhysics(radius_cm=7.0, miss=0.1, neighbour=0.3, wrong=0.05))
    read = noisy.read_many(points, rng)
    in_range = first >= 0
    assert abs((read[in_range] < 0).mean() - 0.1) < 0.01
    assert (read[~in_range] < 0).all()  # nothing in range, nothing read: not even a wrong ID
    answered = in_range & (read >= 0)
    has_second = answered & (second >= 0)
    neighbour_share = (read[has_second] == second[has_second]).mean()
    assert abs(neighbour_share - 0.95 * 0.3) < 0.02
    alone = answered & (second < 0)
    other = read[alone] != first[alone]
    assert abs(other.mean() - 0.05) < 0.02  # only a wrong ID can replace a lone tag
    assert set(read[answered]) <= set(range(len(noisy.tags)))


def test_always_missing_reader_reads_nothing() -> None:
    physics = CarpetPhysics(CARPET, ReadPhysics(miss=1.0))
    rng = np.random.default_rng(0)
    assert (physics.read_many(np.array([[50.0, 50.0]] * 100), rng) == -1).all()
    assert physics.read_one(50.0, 50.0, rng) == -1


def test_seeded_simulation_is_reproducible() -> None:
    physics = CarpetPhysics(CARPET, ReadPhysics(miss=0.05, neighbour=0.05, wrong=0.02))
    offsets = layout_of(STAND).offsets_array

    def run(seed: int):
        rng = np.random.default_rng(seed)
        poses = random_poses(CARPET, STAND.a, STAND.b, 500, rng)
        return poses, simulate_scans(physics, offsets, poses, rng)[0]

    first, again, other = run(4), run(4), run(5)
    assert np.array_equal(first[0], again[0]) and np.array_equal(first[1], again[1])
    assert not np.array_equal(first[1], other[1])
    physics_json = random_sweep(STAND, CARPET, ReadPhysics(), poses=300, seed=9)
    assert physics_json == random_sweep(STAND, CARPET, ReadPhysics(), poses=300, seed=9)


def test_random_poses_keep_the_footprint_on_the_carpet() -> None:
    poses = random_poses(CARPET, STAND.a, STAND.b, 5000, np.random.default_rng(2))
    corners = np.array([[sx * STAND.a / 2, sy * STAND.b / 2] for sx in (-1, 1) for sy in (-1, 1)])
    points = reader_points(corners, poses)
    assert (points[..., 0] >= -1e-9).all() and (points[..., 0] <= CARPET.width + 1e-9).all()
    assert (points[..., 1] >= -1e-9).all() and (points[..., 1] <= CARPET.height + 1e-9).all()
    assert poses[:, 2].min() >= 0 and poses[:, 2].max() < 360
    # Uniform heading: every quadrant about equally often.
    assert np.histogram(poses[:, 2], bins=4, range=(0, 360))[0].min() > 1100


def test_footprint_larger_than_the_carpet_is_an_error() -> None:
    with pytest.raises(SimulationError, match="does not fit"):
        random_poses(CARPET, 200.0, 200.0, 10, np.random.default_rng(0))


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"radius_cm": 0.0}, "radius"),
        ({"miss": 1.5}, "miss"),
        ({"neighbour": -0.1}, "neighbour"),
        ({"wrong": 2}, "wrong"),
    ],
)
def test_bad_physics_is_a_clear_error(kwargs, words: str) -> None:
    with pytest.raises(SimulationError, match=words) as info:
        ReadPhysics(**kwargs)
    assert isinstance(info.value, AgentError)


def test_replay_counts_every_scan_and_splits_by_readers() -> None:
    result = replay(STAND, CARPET, ReadPhysics(), np.array(TEST2), repeats=20, seed=3)
    for name in ("paper", "rigid"):
        summary = result[name]
        assert summary["scans"] == 16 * 20
        assert sum(split["scans"] for split in summary["by_readers"].values()) == 16 * 20
        assert summary["no_fix"] == round((1 - summary["fix_rate"]) * summary["scans"])
        assert math.isfinite(summary["position_mean_cm"]) and math.isfinite(summary["heading_mean_deg"])


@settings(max_examples=100, deadline=None)
@given(x=st.floats(40, 260), y=st.floats(40, 140), heading=st.floats(0, 359.99))
def test_noiseless_scan_round_trips_within_the_read_distance(x: float, y: float, heading: float) -> None:
    layout = layout_of(STAND)
    poses = np.array([[x, y, heading]])
    _, points, mask = simulate_scans(CLEAN, layout.offsets_array, poses, np.random.default_rng(0))
    antennas = reader_points(layout.offsets_array, poses)[0]
    read = mask[0]
    worst = float(np.hypot(*(points[0, read] - antennas[read]).T).max())
    assert worst <= NOISELESS.radius_cm
    answers = estimate_batch(STAND, CARPET, points, mask, tolerance=1e6)
    if read.all():  # centred offsets: the fitted centre is the mean of the read errors
        assert math.hypot(answers.x[0] - x, answers.y[0] - y) <= worst + 1e-9
    else:
        assert read.sum() >= 2 and np.isfinite(answers.heading[0])
