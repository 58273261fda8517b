"""The README's accuracy promises, measured side by side in one run of the vectorized sweep.

Paper setup (the smart-room stand on the 3 x 5 pad checkerboard carpet), read radius
7 cm, 5 % misses, 5 % neighbour reads, 10,000 random poses: the rigid fit's mean
position error is at most 2.0 cm and its mean heading error at most 2.5°, at least
1.7x better than the paper's estimator on both. With 2 % wrong-ID reads added, the
rigid fit with rejection stays under 2.5 cm and 3°.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from roomsense.agents.runtime import load_deployment
from roomsense.agents.sim.carpet import ReadPhysics, random_sweep

ROOT = Path(__file__).resolve().parents[3]
DEPLOYMENT = load_deployment(ROOT / "deployments" / "smart-room")
CARPET = DEPLOYMENT.carpet()
STAND = DEPLOYMENT.object("stand")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rigid_beats_the_paper_at_the_paper_setup(seed: int) -> None:
    result = random_sweep(STAND, CARPET, ReadPhysics(radius_cm=7.0, miss=0.05, neighbour=0.05), poses=10_000, seed=seed)
    paper, rigid = result["paper"], result["rigid"]
    assert paper["scans"] == rigid["scans"] == 10_000
    assert rigid["position_mean_cm"] <= 2.0
    assert rigid["heading_mean_deg"] <= 2.5
    assert paper["position_mean_cm"] >= 1.7 * rigid["position_mean_cm"]
    assert paper["heading_mean_deg"] >= 1.7 * rigid["heading_mean_deg"]
    assert rigid["fix_rate"] >= 0.99


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rejection_holds_with_wrong_id_reads(seed: int) -> None:
    physics = ReadPhysics(radius_cm=7.0, miss=0.05, neighbour=0.05, wrong=0.02)
    result = random_sweep(STAND, CARPET, physics, poses=10_000, seed=seed)
    paper, rigid = result["paper"], result["rigid"]
    assert rigid["position_mean_cm"] < 2.5
    assert rigid["heading_mean_deg"] < 3.0
    assert rigid["rejected"] > 0  # wrong reads were caught, not averaged in
    assert rigid["no_fix"] == 10_000 - round(rigid["fix_rate"] * 10_000)
    assert rigid["fix_rate"] >= 0.98
    assert paper["position_mean_cm"] > 2 * rigid["position_mean_cm"]


def test_rigid_sigmas_match_the_errors_they_describe() -> None:
    """sigma_xy is the radial RMS error, sigma_heading the RMS heading error: both within 30 % of the truth."""
    import numpy as np

    from roomsense.agents.sim.carpet import CarpetPhysics, pose_errors, random_poses, simulate_scans
    from roomsense.protocol.estimators import FIX, estimate_batch, layout_of

    rng = np.random.default_rng(0)
    physics = CarpetPhysics(CARPET, ReadPhysics(radius_cm=7.0, miss=0.05, neighbour=0.05, wrong=0.02))
    poses = random_poses(CARPET, STAND.a, STAND.b, 10_000, rng)
    _, points, mask = simulate_scans(physics, layout_of(STAND).offsets_array, poses, rng)
    answers = estimate_batch(STAND, CARPET, points, mask)
    position, heading = pose_errors(poses, answers.x, answers.y, answers.heading)
    fixed = answers.status == FIX
    rms = lambda values: float(np.sqrt(np.mean(values[fixed] ** 2)))  # noqa: E731
    assert 0.7 < rms(position) / rms(answers.sigma_xy) < 1.3
    assert 0.7 < rms(heading) / rms(answers.sigma_heading) < 1.3
