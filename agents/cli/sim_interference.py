"""``roomsense sim interference``: reproduce one of the interference paper's figures 3-10."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from roomsense.agents.sim.interference_figures import FIGURES, figure, run_figure, text_table, write_csv, write_png

from .command import Command


def _configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--figure", "-f", required=True, choices=[*FIGURES, "all"], help="figure to reproduce")
    parser.add_argument("--runs", "-n", type=int, default=1000, help="independent runs per point (default: 1000)")
    parser.add_argument("--seed", "-s", type=int, default=0, help="random seed (default: 0)")
    parser.add_argument(
        "--out", "-o", default="var/figures", help="output folder for CSV and PNG (default var/figures, git-ignored)"
    )
    parser.add_argument("--nls", action="store_true", help="add the nonlinear least-squares refinement as NLS")
    parser.add_argument(
        "--fading",
        choices=("variance", "sigma"),
        default="variance",
        help="read the fading degree of figs. 6a/8a as sigma^2 (default) or as sigma, in dB",
    )
    parser.add_argument("--no-plot", action="store_true", help="write no PNG even when matplotlib is installed")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bar")


def _progress_bar(figure_id: str):  # type: ignore[no-untyped-def]
    def show(done: int, total: int) -> None:
        width = 30
        filled = round(width * done / total)
        sys.stderr.write(f"\rfig. {figure_id:>3} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}")
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return show


def _run(args: argparse.Namespace) -> int:
    ids = list(FIGURES) if args.figure == "all" else [args.figure]
    out = Path(args.out)
    for figure_id in ids:
        fig = figure(figure_id)
        progress = None if args.quiet else _progress_bar(figure_id)
        data = run_figure(fig, args.runs, args.seed, nls=args.nls, fading=args.fading, progress=progress)
        suffix = "-sigma" if args.fading == "sigma" and fig.x_name == "sigma2" else ""
        csv_path = write_csv(data, out / f"fig{figure_id}{suffix}.csv")
        print(text_table(data))
        written = [str(csv_path)]
        if not args.no_plot and write_png(data, out / f"fig{figure_id}{suffix}.png"):
            written.append(str(out / f"fig{figure_id}{suffix}.png"))
        elif not args.no_plot:
            written.append("no PNG: install the 'plot' extra: pip install 'roomsense[plot]' (matplotlib)")
        print("wrote " + ", ".join(written) + "\n", flush=True)
    return 0


COMMANDS = [
    Command(
        path=("sim", "interference"),
        help="simulate terminals over a tag grid and write a figure of the interference paper as CSV (+ PNG)",
        configure=_configure,
        run=_run,
        group_help="simulations",
    )
]
