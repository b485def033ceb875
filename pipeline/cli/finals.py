"""`python -m pipeline finals`: the final win rates of every finished run in the cache, and
`--check` / `--tables --merge` against the published tables (`pipeline.analysis.finals`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.cli.tables import add_graph_arguments, graph_of
from pipeline.core.errors import UserError

# The analysis and the report (pandas, scipy) load in run and check, not when the parser is
# built: --help answers at once. So --margin and --alpha default to None, and check takes the
# report's defaults (pipeline.report.stats) for them.


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_graph_arguments(p)
    p.add_argument(
        "--tables",
        action="store_true",
        help="also write results/runs.parquet and references.parquet of the finished runs",
    )
    p.add_argument(
        "--merge",
        action="store_true",
        help="with --tables: keep the published runs and add the finished ones (after checking "
        "that the runs both hold are identical)",
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="write nothing; compare the finished runs with the published tables (exit 1 if any differ)",
    )
    p.add_argument(
        "--margin",
        type=_fraction,
        default=None,
        help="with --check: the equivalence margin of a cell's final win rate (default: "
        "the report's, pipeline.report.stats.EQUIVALENCE_MARGIN)",
    )
    p.add_argument(
        "--alpha",
        type=_fraction,
        default=None,
        help="with --check: the level of each of the two one-sided tests (default: "
        "the report's, pipeline.report.stats.EQUIVALENCE_ALPHA)",
    )
    p.add_argument(
        "--against",
        type=Path,
        default=None,
        metavar="DIR",
        help="with --check: the folder of the published runs.parquet / references.parquet "
        "(default: the results folder)",
    )


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value < 0.5:
        raise argparse.ArgumentTypeError(f"expected a number between 0 and 0.5, got {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    from pipeline.analysis.finals import finals, to_markdown
    from pipeline.report.io import write_bytes
    from pipeline.report.table import ReportError

    results, keys = graph_of(args)
    if args.check:
        return check(args, results, keys)
    for flag, value in (("--against", args.against), ("--margin", args.margin), ("--alpha", args.alpha)):
        if value is not None:
            raise UserError(f"{flag} is an option of --check")
    if args.merge and not args.tables:
        raise UserError("--merge is an option of --tables")
    try:
        df = finals(results, write_tables=args.tables, keys=keys, merge=args.merge)
    except ReportError as err:
        raise UserError(str(err)) from None
    df = df.sort_values(["obstacles", "scale", "variant", "algorithm", "env_steps"], kind="stable")
    tables = results / "tables"
    write_bytes(tables / "finals.csv", df.to_csv(index=False, float_format="%.4f").encode())
    write_bytes(tables / "finals.md", to_markdown(df).encode())
    print(to_markdown(df), end="")
    return 0


def check(args: argparse.Namespace, results: Path, keys: list[str]) -> int:
    """`--check`: exit status 1 if a finished run differs from its published rows (bit for
    bit); where some do, each cell's verdict of the equivalence test is printed too."""
    from pipeline.analysis.finals import check_summary, compare_tables, finished_runs, hosts, verdict_summary, verdicts
    from pipeline.report.stats import EQUIVALENCE_ALPHA, EQUIVALENCE_MARGIN
    from pipeline.report.table import ReportError, collect_tables

    if args.tables:
        raise UserError("--check writes nothing; leave out --tables")
    published = args.against or results
    if not Path(published).is_dir():
        raise UserError(f"--against {published}: not a directory")
    run_dirs = finished_runs(results, keys)
    margin = EQUIVALENCE_MARGIN if args.margin is None else args.margin
    alpha = EQUIVALENCE_ALPHA if args.alpha is None else args.alpha
    try:
        runs, refs = collect_tables(run_dirs)
        report = compare_tables(runs, refs, published)
        cells = verdicts(runs, refs, published, report, margin, alpha)
    except (ReportError, ValueError) as err:
        raise UserError(str(err)) from None
    print(check_summary(report, published), end="")
    if run_dirs:
        print(f"rerun on: {hosts(run_dirs)}")
    print(verdict_summary(cells, margin, alpha), end="")
    return 1 if (report["status"] == "differs").any() else 0
