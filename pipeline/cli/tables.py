"""The options and the output shared by the commands that tabulate a profile's finished runs
(`finals`, `crashes`, `masking`): which cache, which graph's runs in it, and for the replay
tables the write to results/tables/<name>.csv and .md."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable

from pipeline.analysis.finals import profile_keys
from pipeline.analysis.replay import merge_published
from pipeline.core import checkpoint as ckpt
from pipeline.cli.flags import add_set
from pipeline.core.errors import UserError
from pipeline.report.io import write_bytes


def add_graph_arguments(p: argparse.ArgumentParser) -> None:
    """--results, --profile and --set: which cache, and which graph's runs in it."""
    p.add_argument("--results", type=Path, default=Path("results"), help="the results folder (default: results)")
    p.add_argument("--profile", default="paper", help="whose runs (default paper)")
    add_set(p, help="as for reproduce: the graph whose runs are read", dest="overrides")


def graph_of(args: argparse.Namespace) -> tuple[Path, list[str]]:
    """(results folder, run keys of the graph) from `add_graph_arguments`' options."""
    results = Path(args.results)
    if results.exists() and not results.is_dir():
        raise UserError(f"--results {results}: is a file, not a results directory")
    if not (results / "cache").is_dir():
        raise UserError(f"{results / 'cache'} does not exist: nothing has run yet")
    try:
        return results, profile_keys(args.profile, args.overrides)
    except ValueError as err:
        raise UserError(str(err)) from None


def add_replay_arguments(p: argparse.ArgumentParser) -> None:
    """The graph's options and --merge, for a table of replayed runs."""
    add_graph_arguments(p)
    p.add_argument("--merge", action="store_true", help="keep the published rows of the runs the cache does not hold")


def publish_table(
    args: argparse.Namespace, name: str, table_of: Callable, to_markdown: Callable, by: tuple[str, ...], empty: str
) -> int:
    """`table_of(results, keys)` over the graph of `add_replay_arguments`' options, (merged and)
    written to results/tables/<name>.csv and <name>.md, and the markdown printed."""
    results, keys = graph_of(args)
    try:
        df = table_of(results, keys)
    except (ValueError, ckpt.CheckpointError) as err:
        raise UserError(str(err)) from None
    if df.empty:
        raise UserError(empty)
    published = results / "tables" / f"{name}.csv"
    if args.merge and published.exists():
        try:
            df = merge_published(published, df, by)
        except ValueError as err:
            raise UserError(str(err)) from None
    write_bytes(published, df.to_csv(index=False, float_format="%.4f").encode())
    write_bytes(published.with_suffix(".md"), to_markdown(df).encode())
    print(to_markdown(df), end="")
    return 0
