"""`python -m pipeline figures`: every figure and table, regenerated from results/ alone.

Reads results/runs.parquet (required), results/references.parquet (optional) and, for Fig. 4,
one 3v3 h-MADDPG episode recording under results/ (see recording.py); writes

    results/figures/fig3.png .. fig9.png, each with fig<k>.csv of the plotted numbers
    results/tables/table1.csv, table1.md, aggregate.csv, aggregate.md
    results/figures/crossplay_<scale>v<scale>.png, from results/tables/crossplay.csv where
    the cross-play stage wrote one
    results/figures/modern.png, from results/tables/modern_curves.csv where the modern stage
    wrote one
    results/tables/ratings.csv, ratings_model.csv, results/figures/ratings.png and
    crossplay_grouped_<scale>v<scale>.png, from results/tables/crossplay_seeds.csv where the
    cross-play stage wrote one (and the champion's rows, tables/champion_seeds.csv)
    results/figures/exploit.png, from results/tables/exploit.csv where the champion
    module's stages wrote one

each atomically. Trains nothing, runs no evaluation (Fig. 5 draws the scenario's initial
scene from the simulator).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.core.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--results", type=Path, default=Path("results"), help="the results folder (default: results)")
    p.add_argument(
        "--fig4-recording",
        type=Path,
        default=None,
        help="the .rrd episode Fig. 4 shows (default: found under --results, see pipeline/report/recording.py)",
    )


def run(args: argparse.Namespace) -> int:
    # matplotlib and the report load here, not when the parser is built: --help answers at once
    import matplotlib

    matplotlib.use("Agg")  # files only, also where a display is set; before the report's imports

    from pipeline.report.champion import draw_figure as draw_exploit
    from pipeline.report.crossplay import draw_heatmaps
    from pipeline.report.figures import build_figures
    from pipeline.report.markdown import write_report
    from pipeline.report.modern import draw_figure as draw_modern
    from pipeline.report.ratings import draw_figures as draw_ratings
    from pipeline.report.ratings import write_ratings
    from pipeline.report.table import ReportError, load_references, load_runs
    from pipeline.report.table1 import build_tables

    results = Path(args.results)
    if results.exists() and not results.is_dir():
        raise UserError(f"--results {results}: is a file, not a results directory")
    try:
        runs = load_runs(results)
        refs = load_references(results)
    except ReportError as err:
        raise UserError(str(err)) from None
    if args.fig4_recording is not None and not args.fig4_recording.is_file():
        raise UserError(
            f"--fig4-recording {args.fig4_recording} "
            f"{'is a directory' if args.fig4_recording.is_dir() else 'does not exist'}"
        )
    built = build_figures(runs, refs, results / "figures", results=results, fig4_recording=args.fig4_recording)
    paths = built.paths + build_tables(runs, refs, results / "tables") + draw_heatmaps(results) + draw_modern(results)
    paths += write_ratings(results) + draw_ratings(results)  # the figure reads the table just written
    paths += draw_exploit(results)
    try:  # the generated tables of REPORT.md, TABLES.md and the README, from the tables just written
        paths += write_report(results)
    except ReportError as err:
        raise UserError(str(err)) from None
    for warning in built.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    print(
        f"wrote {len(paths)} files from {results / 'runs.parquet'} ({len(runs)} rows): "
        f"{results / 'figures'}/, {results / 'tables'}/"
    )
    return 0
