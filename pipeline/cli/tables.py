"""The options and the output shared by the commands that tabulate a profile's finished runs
(`finals`, `crashes`, `masking`): which cache, which graph's runs in it, and for the replay
tables the write to results/tables/<name>.csv and .md."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable

from pipeline.cli.flags import add_set
from pipeline.core.errors import UserError
from pipeline.core.progress import progress

# The analyses (pandas, torch) load in the functions a command's run calls, not when its
# parser is built: --help answers at once.


def add_graph_arguments(p: argparse.ArgumentParser) -> None:
    """--results, --profile and --set: which cache, and which graph's runs in it."""
    p.add_argument("--results", type=Path, default=Path("results"), help="the results folder (default: results)")
    p.add_argument("--profile", default="paper", help="whose runs (default paper)")
    add_set(p, help="as for reproduce: the graph whose runs are read", dest="overrides")


def graph_of(args: argparse.Namespace) -> tuple[Path, list[str]]:
    """(results folder, run keys of the graph) from `add_graph_arguments`' options."""
    from pipeline.analysis.finals import profile_keys

    results = Path(args.results)
    if results.exists() and not results.is_dir():
        raise UserError(f"--results {results}: is a file, not a results directory")
    if not (results / "cache").is_dir():
        raise UserError(
            f"{results / 'cache'} does not exist: nothing has run into {results} here (the cache is not "
            f"committed; the published tables are in {results / 'tables'}/, and `status` says what else is)"
        )
    try:
        return results, profile_keys(args.profile, args.overrides)
    except ValueError as err:
        raise UserError(str(err)) from None


def add_replay_arguments(p: argparse.ArgumentParser) -> None:
    """The graph's options and --merge, for a table of replayed runs."""
    add_graph_arguments(p)
    p.add_argument("--merge", action="store_true", help="keep the published rows of the runs the cache does not hold")


def publish_table(
    args: argparse.Namespace,
    name: str,
    table_of: Callable,
    to_markdown: Callable,
    by: tuple[str, ...],
    empty: str,
    from_published: Callable | None = None,
) -> int:
    """`table_of(results, keys, each)` over the graph of `add_replay_arguments`' options (`each`
    puts a bar over the runs it replays), (merged and) written to results/tables/<name>.csv
    and <name>.md, and the markdown printed. Without a cache (a fresh clone: it is not
    committed), `from_published(profile, each)` measures the published policies instead, and
    its table is printed, not written over the published one."""
    from pipeline.analysis.replay import merge_published
    from pipeline.core import checkpoint as ckpt
    from pipeline.report.io import write_bytes

    cache = Path(args.results) / "cache"
    if from_published is not None and not cache.is_dir() and not Path(args.results).is_file():
        return _print_published(args, name, from_published, to_markdown, cache)
    results, keys = graph_of(args)
    try:
        df = table_of(results, keys, lambda runs: progress(runs, f"{name}: replaying"))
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


def _print_published(
    args: argparse.Namespace, name: str, from_published: Callable, to_markdown: Callable, cache: Path
) -> int:
    from pipeline.core import checkpoint as ckpt

    try:
        df = from_published(args.profile, lambda entries: progress(entries, f"{name}: replaying", "policy"))
    except (ValueError, ckpt.CheckpointError) as err:
        raise UserError(str(err)) from None
    if df.empty:
        raise UserError(
            f"{cache} does not exist (the cache is not committed), and no published policy of profile "
            f"{args.profile} is one `{name}` measures; the published table is {Path(args.results) / 'tables'}/{name}.md"
        )
    print(
        f"{cache} does not exist (the cache is not committed): measured from the {len(df)} published "
        f"policies of profile {args.profile} instead; nothing written",
        file=sys.stderr,
    )
    print(to_markdown(df), end="")
    return 0
