"""The interference paper's figures 3-10 as simulator sweeps: one x variable, one column per series.

Figures 3, 6-10 plot the MLE (m) of SA, WA and ML; figure 4 the tag reading time T_TR (ms) of
pure (PA) and slotted (SA) Aloha; figure 5 the processing cost (flops) of SA, WA and ML.
Parameters not varied keep Table 2's defaults. ``fading="sigma"`` reads the paper's fading
degree as the standard deviation in dB instead of the variance (see docs/interference.md).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from roomsense.agents.runtime import SimulationError

from .interference import SimParams, SimResult, simulate

Kind = Literal["mle", "reading", "flops"]
FadingReading = Literal["variance", "sigma"]
DELTAS = (1.0, 2.0, 3.0, 4.0, 5.0)


@dataclass(frozen=True)
class Figure:
    id: str
    title: str
    x_name: str
    x_label: str
    kind: Kind
    x_values: tuple[float, ...]
    build: Callable[[float], SimParams]

    @property
    def series(self) -> tuple[str, ...]:
        return ("PA", "SA") if self.kind == "reading" else ("SA", "WA", "ML")

    @property
    def y_label(self) -> str:
        return {"mle": "MLE (m)", "reading": "tag reading time T_TR (ms)", "flops": "processing cost (flops)"}[
            self.kind
        ]


def _single(**fixed: float) -> Callable[[float], SimParams]:
    def build(delta: float) -> SimParams:
        return SimParams(spacing=delta, **fixed)  # type: ignore[arg-type]

    return build


def _vary(name: str, **fixed: float) -> Callable[[float], SimParams]:
    def build(value: float) -> SimParams:
        values = {**fixed, name: int(value) if name == "users" else value}
        return SimParams(**values)  # type: ignore[arg-type]

    return build


FIGURES: dict[str, Figure] = {
    "3a": Figure(
        "3a",
        "MLE vs inter-tag spacing, Rmax = 3 m, 1 user",
        "delta",
        "inter-tag spacing δ (m)",
        "mle",
        DELTAS,
        _single(read_range=3.0),
    ),
    "3b": Figure(
        "3b",
        "MLE vs inter-tag spacing, Rmax = 5 m, 1 user",
        "delta",
        "inter-tag spacing δ (m)",
        "mle",
        DELTAS,
        _single(read_range=5.0),
    ),
    "4a": Figure(
        "4a",
        "Tag reading time vs inter-tag spacing, Rmax = 3 m",
        "delta",
        "inter-tag spacing δ (m)",
        "reading",
        DELTAS,
        _single(read_range=3.0),
    ),
    "4b": Figure(
        "4b",
        "Tag reading time vs inter-tag spacing, Rmax = 5 m",
        "delta",
        "inter-tag spacing δ (m)",
        "reading",
        DELTAS,
        _single(read_range=5.0),
    ),
    "5a": Figure(
        "5a",
        "Processing cost vs inter-tag spacing, Rmax = 3 m",
        "delta",
        "inter-tag spacing δ (m)",
        "flops",
        DELTAS,
        _single(read_range=3.0),
    ),
    "5b": Figure(
        "5b",
        "Processing cost vs inter-tag spacing, Rmax = 5 m",
        "delta",
        "inter-tag spacing δ (m)",
        "flops",
        DELTAS,
        _single(read_range=5.0),
    ),
    "6a": Figure(
        "6a",
        "MLE vs fading degree, 1 user, δ = 2 m, Rmax = 5 m",
        "sigma2",
        "fading degree σ² (dB)",
        "mle",
        (2.0, 3.0, 4.0, 5.0, 6.0),
        _vary("fading_var_db", spacing=2.0, read_range=5.0),
    ),
    "6b": Figure(
        "6b",
        "MLE vs material interference, 1 user, δ = 2 m, Rmax = 5 m",
        "alpha",
        "material interference α",
        "mle",
        (0.0, 0.2, 0.4, 0.6, 0.8, 1.0),
        _vary("miss", spacing=2.0, read_range=5.0),
    ),
    "7a": Figure(
        "7a",
        "MLE vs inter-tag spacing, Rmax = 3 m, 20 users, β = 1",
        "delta",
        "inter-tag spacing δ (m)",
        "mle",
        DELTAS,
        _single(read_range=3.0, users=20),
    ),
    "7b": Figure(
        "7b",
        "MLE vs inter-tag spacing, Rmax = 5 m, 20 users, β = 1",
        "delta",
        "inter-tag spacing δ (m)",
        "mle",
        DELTAS,
        _single(read_range=5.0, users=20),
    ),
    "8a": Figure(
        "8a",
        "MLE vs fading degree, 20 users, δ = 1 m, Rmax = 3 m",
        "sigma2",
        "fading degree σ² (dB)",
        "mle",
        (2.0, 3.0, 4.0, 5.0, 6.0),
        _vary("fading_var_db", spacing=1.0, read_range=3.0, users=20),
    ),
    "8b": Figure(
        "8b",
        "MLE vs material interference, 20 users, δ = 1 m, Rmax = 3 m",
        "alpha",
        "material interference α",
        "mle",
        (0.0, 0.2, 0.4, 0.6, 0.8, 1.0),
        _vary("miss", spacing=1.0, read_range=3.0, users=20),
    ),
    "9a": Figure(
        "9a",
        "MLE vs number of users, β = 1, δ = 1 m, Rmax = 3 m",
        "users",
        "number of users |U|",
        "mle",
        (1, 10, 20, 30, 40, 50),
        _vary("users", spacing=1.0, read_range=3.0, scan_low=1.0),
    ),
    "9b": Figure(
        "9b",
        "MLE vs number of users, β = 0, δ = 1 m, Rmax = 3 m",
        "users",
        "number of users |U|",
        "mle",
        (1, 10, 20, 30, 40, 50),
        _vary("users", spacing=1.0, read_range=3.0, scan_low=0.0),
    ),
    "10a": Figure(
        "10a",
        "MLE vs read range, β = 1, 40 users, δ = 1 m",
        "rmax",
        "read range Rmax (m)",
        "mle",
        (3.0, 3.5, 4.0, 4.5, 5.0),
        _vary("read_range", spacing=1.0, users=40, scan_low=1.0),
    ),
    "10b": Figure(
        "10b",
        "MLE vs read range, β = 0, 40 users, δ = 1 m",
        "rmax",
        "read range Rmax (m)",
        "mle",
        (3.0, 3.5, 4.0, 4.5, 5.0),
        _vary("read_range", spacing=1.0, users=40, scan_low=0.0),
    ),
}


@dataclass
class FigureData:
    """One figure's numbers: ``columns`` holds the series, ``details`` what explains them."""

    figure: Figure
    x: list[float]
    columns: dict[str, list[float]]
    details: dict[str, list[float]] = field(default_factory=dict)

    def header(self) -> list[str]:
        return [self.figure.x_name, *self.columns]


def _point_value(figure: Figure, result: SimResult, series: str, params: SimParams) -> float:
    if figure.kind == "mle":
        return result.mle(series.lower())
    if figure.kind == "reading":
        return 1e3 * result.mean_reading_time("pure" if series == "PA" else "slotted", params.aloha)
    return result.mean_flops(series.lower())


def figure(figure_id: str) -> Figure:
    try:
        return FIGURES[figure_id]
    except KeyError:
        raise SimulationError(f"unknown figure {figure_id!r} (known: {', '.join(FIGURES)})") from None


def run_figure(
    fig: Figure,
    runs: int = 1000,
    seed: int = 0,
    *,
    nls: bool = False,
    fading: FadingReading = "variance",
    chunk: int = 250,
    progress: Callable[[int, int], None] | None = None,
) -> FigureData:
    """Sweep the figure's x values with ``runs`` runs each; ``progress(done, total)`` after every chunk."""
    if runs < 1:
        raise SimulationError(f"runs must be >= 1, got {runs}")
    series = list(fig.series) + (["NLS"] if nls and fig.kind != "reading" else [])
    algorithms = tuple(s.lower() for s in series) if fig.kind != "reading" else ("sa",)
    columns: dict[str, list[float]] = {name: [] for name in series}
    details: dict[str, list[float]] = {"tags": [], "localized": []}
    total = len(fig.x_values) * math.ceil(runs / chunk)
    done = 0
    for index, x in enumerate(fig.x_values):
        params = fig.build(x)
        if fig.x_name == "sigma2" and fading == "sigma":
            params = params.with_(fading_var_db=x * x)
        rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
        parts = []
        for start in range(0, runs, chunk):
            parts.append(simulate(params, min(chunk, runs - start), seed=rng, algorithms=algorithms))
            done += 1
            if progress is not None:
                progress(done, total)
        result = SimResult.concat(parts)
        for name in series:
            columns[name].append(_point_value(fig, result, name, params))
        details["tags"].append(result.mean_tags())
        details["localized"].append(result.localized_fraction())
    return FigureData(fig, list(fig.x_values), columns, details)


# ---------------------------------------------------------------- output


def write_csv(data: FigureData, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(data.header())
        for i, x in enumerate(data.x):
            writer.writerow([_fmt(x), *(_fmt(values[i]) for values in data.columns.values())])
    return path


def text_table(data: FigureData) -> str:
    """The figure as an aligned text table, with the mean number of tags read and the localized share."""
    head = [*data.header(), "tags", "localized"]
    rows = [
        [
            _fmt(x),
            *(_fmt(v[i]) for v in data.columns.values()),
            _fmt(data.details["tags"][i]),
            f"{100 * data.details['localized'][i]:.1f}%",
        ]
        for i, x in enumerate(data.x)
    ]
    widths = [max(len(str(c)) for c in col) for col in zip(head, *rows, strict=True)]
    lines = [f"Fig. {data.figure.id}: {data.figure.title} [{data.figure.y_label}]"]
    for row in (head, *rows):
        lines.append("  ".join(str(c).rjust(w) for c, w in zip(row, widths, strict=True)))
    return "\n".join(lines)


def write_png(data: FigureData, path: Path) -> bool:
    """Plot the figure when matplotlib is installed (extra ``plot``); False when it is not."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for (name, values), marker in zip(data.columns.items(), "os^dv", strict=False):
        ax.plot(data.x, values, marker=marker, label=name)
    if data.figure.kind != "mle":
        ax.set_yscale("log")
    ax.set_xlabel(data.figure.x_label)
    ax.set_ylabel(data.figure.y_label)
    ax.set_title(f"Fig. {data.figure.id}", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def _fmt(value: float) -> str:
    if isinstance(value, int) or float(value).is_integer():
        return str(int(value))
    return f"{value:.4g}"
