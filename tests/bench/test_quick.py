"""Every benchmark runs to its end in its quick mode, so none can break unnoticed (the figures are not checked)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"
BENCHMARKS = sorted(path.name for path in BENCH.glob("*.py"))


def test_every_benchmark_is_listed() -> None:
    assert len(BENCHMARKS) >= 8, BENCHMARKS


@pytest.mark.parametrize("name", BENCHMARKS)
def test_benchmark_quick_mode_runs_to_the_end(name: str, tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, str(BENCH / name), "--quick"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, (
        f"{name} --quick exited {done.returncode}:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    )
    assert done.stdout.strip(), f"{name} --quick printed nothing"
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
