"""`python -m pipeline masking`: how often h-MADDPG's high level wants an unavailable macro
(`pipeline.analysis.masking`)."""

from __future__ import annotations

import argparse

from pipeline.cli.tables import add_replay_arguments, publish_table


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_replay_arguments(p)


def run(args: argparse.Namespace) -> int:
    # the replays (torch) load here, not when the parser is built: --help answers at once
    from pipeline.analysis.masking import published_masking_table, masking_table, to_markdown

    return publish_table(
        args,
        "masking",
        masking_table,
        to_markdown,
        by=("scale", "variant", "seed"),
        empty="no finished h-MADDPG run without obstacles in this profile's graph",
        from_published=published_masking_table,
    )
