"""`python -m pipeline finals`: the final win rates of every finished run in the cache, and
`--check` / `--tables --merge` against the published tables (`pipeline.analysis.finals`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.analysis.finals import check_against, check_summary, finals, to_markdown
from pipeline.cli.tables import add_graph_arguments, graph_of
from pipeline.core.errors import UserError
from pipeline.report.io import write_bytes
from pipeline.report.table import ReportError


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
        "--against",
        type=Path,
        default=None,
        metavar="DIR",
        help="with --check: the folder of the published runs.parquet / references.parquet "
        "(default: the results folder)",
    )


def run(args: argparse.Namespace) -> int:
    results, keys = graph_of(args)
    if args.check:
        return check(args, results, keys)
    if args.against is not None:
        raise UserError("--against is an option of --check")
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
    """`--check`: exit status 1 if a finished run differs from its published rows."""
    if args.tables:
        raise UserError("--check writes nothing; leave out --tables")
    published = args.against or results
    if not Path(published).is_dir():
        raise UserError(f"--against {published}: not a directory")
    try:
        report = check_against(results, published, keys)
    except (ReportError, ValueError) as err:
        raise UserError(str(err)) from None
    print(check_summary(report, published), end="")
    return 1 if (report["status"] == "differs").any() else 0
