"""The interference simulator: reproducible, and showing the paper's main findings at its defaults; its command."""

from __future__ import annotations

import csv
import itertools
from pathlib import Path

import numpy as np
import pytest

from roomsense.agents.cli import main
from roomsense.agents.runtime import SimulationError
from roomsense.agents.sim.interference import SimParams, simulate
from roomsense.agents.sim.interference_figures import FIGURES, figure, run_figure, text_table, write_csv

RUNS = 1500


def mle(params: SimParams, runs: int = RUNS, seed: int = 3, algorithms=("sa", "wa", "ml")) -> dict[str, float]:
    result = simulate(params, runs, seed=seed, algorithms=algorithms)
    return {name: result.mle(name) for name in algorithms}


def test_same_seed_same_result_and_other_seed_differs() -> None:
    params = SimParams(users=5)
    a = simulate(params, 50, seed=11)
    b = simulate(params, 50, seed=11)
    c = simulate(params, 50, seed=12)
    assert np.array_equal(a.tags, b.tags)
    assert np.allclose(a.errors["ml"], b.errors["ml"], equal_nan=True)
    assert not np.array_equal(a.tags, c.tags)


@pytest.mark.parametrize("read_range", [3.0, 5.0])
def test_single_user_mle_grows_with_spacing_and_is_under_half_a_metre_up_to_2_m(read_range: float) -> None:
    by_delta = {delta: mle(SimParams(spacing=delta, read_range=read_range)) for delta in (1.0, 2.0, 3.0, 4.0, 5.0)}
    for name in ("sa", "wa", "ml"):
        series = [by_delta[d][name] for d in sorted(by_delta)]
        assert all(later > earlier for earlier, later in itertools.pairwise(series)), (name, series)
    for delta in (1.0, 2.0):
        assert by_delta[delta]["wa"] < 0.5
        assert by_delta[delta]["ml"] < 0.5
    # accuracy ranks SA < WA < ML where enough tags are read
    for delta in (1.0, 2.0):
        assert by_delta[delta]["ml"] < by_delta[delta]["wa"] < by_delta[delta]["sa"]


def test_material_interference_hurts_averaging_more_than_multilateration() -> None:
    clean = mle(SimParams(miss=0.0))
    harsh = mle(SimParams(miss=1.0))
    assert harsh["sa"] - clean["sa"] > 2 * (harsh["ml"] - clean["ml"])
    assert harsh["wa"] - clean["wa"] > 2 * (harsh["ml"] - clean["ml"])


def test_fading_hurts_multilateration_most() -> None:
    mild = mle(SimParams(fading_var_db=4.0))
    strong = mle(SimParams(fading_var_db=36.0))
    assert strong["ml"] / mild["ml"] > strong["wa"] / mild["wa"]
    assert strong["ml"] > strong["wa"]  # sigma = 6 dB: ML falls behind WA, as in the paper's fig. 6a


def test_users_interfere_and_beta_zero_relieves_it() -> None:
    base = dict(spacing=1.0, read_range=3.0)
    alone = mle(SimParams(users=1, **base), runs=300)
    crowded = mle(SimParams(users=40, scan_low=1.0, **base), runs=100)
    coordinated = mle(SimParams(users=40, scan_low=0.0, **base), runs=100)
    for name in ("sa", "wa", "ml"):
        assert crowded[name] > coordinated[name] > alone[name]


def test_collisions_remove_tags_and_can_be_turned_off() -> None:
    params = SimParams(users=30, spacing=1.0, read_range=3.0)
    with_collisions = simulate(params, 60, seed=2)
    without = simulate(params.with_(collisions=False, reader_interference=False), 60, seed=2)
    assert with_collisions.mean_tags() < without.mean_tags()
    assert with_collisions.localized_fraction() < without.localized_fraction() == 1.0


def test_bad_parameters_name_the_parameter() -> None:
    with pytest.raises(SimulationError, match="spacing"):
        SimParams(spacing=0.0)
    with pytest.raises(SimulationError, match="scan_low"):
        SimParams(scan_low=1.5)
    with pytest.raises(SimulationError, match="runs"):
        simulate(SimParams(), 0)
    with pytest.raises(SimulationError, match="unknown algorithms"):
        simulate(SimParams(), 5, algorithms=("sa", "knn"))
    with pytest.raises(SimulationError, match="unknown figure '11'"):
        figure("11")


def test_every_figure_is_defined_with_the_paper_series() -> None:
    assert sorted(FIGURES) == sorted(f"{n}{p}" for n in range(3, 11) for p in "ab")
    assert FIGURES["4a"].series == ("PA", "SA")
    assert FIGURES["9b"].series == ("SA", "WA", "ML")


def test_figure_csv_has_the_x_column_then_one_per_series(tmp_path) -> None:  # type: ignore[no-untyped-def]
    calls: list[tuple[int, int]] = []
    data = run_figure(figure("4b"), runs=40, seed=1, chunk=20, progress=lambda d, t: calls.append((d, t)))
    path = write_csv(data, tmp_path / "fig4b.csv")
    rows = list(csv.reader(path.open()))
    assert rows[0] == ["delta", "PA", "SA"]
    assert [float(r[0]) for r in rows[1:]] == [1.0, 2.0, 3.0, 4.0, 5.0]
    pure = [float(r[1]) for r in rows[1:]]
    slotted = [float(r[2]) for r in rows[1:]]
    assert all(p >= s for p, s in zip(pure, slotted, strict=True))
    assert pure[0] > pure[-1]
    assert calls[-1] == (10, 10)
    assert "Fig. 4b" in text_table(data)


def test_flops_figure_ranks_the_algorithms() -> None:
    data = run_figure(figure("5a"), runs=40, seed=1, nls=True)
    assert list(data.columns) == ["SA", "WA", "ML", "NLS"]
    first = [data.columns[name][0] for name in data.columns]
    assert first == sorted(first)


def test_sim_interference_writes_the_figure_csv_and_a_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status = main(["sim", "interference", "--figure", "3a", "--runs", "30", "--seed", "4", "--out", str(tmp_path)])
    assert status == 0
    out, err = capsys.readouterr()
    rows = list(csv.reader((tmp_path / "fig3a.csv").open()))
    assert rows[0] == ["delta", "SA", "WA", "ML"]
    assert len(rows) == 6
    assert "Fig. 3a" in out and "localized" in out
    assert "fig.  3a [" in err and err.rstrip().endswith("5/5")  # one chunk per point


def test_sim_interference_sigma_reading_has_its_own_file(tmp_path: Path) -> None:
    args = ["sim", "interference", "-f", "6a", "-n", "10", "--fading", "sigma", "--nls", "-q", "--no-plot"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    rows = list(csv.reader((tmp_path / "fig6a-sigma.csv").open()))
    assert rows[0] == ["sigma2", "SA", "WA", "ML", "NLS"]
