"""`python -m pipeline crashes`: how the trained learners' red UAVs are lost with obstacles
(`pipeline.analysis.crashes`)."""

from __future__ import annotations

import argparse

from pipeline.cli.tables import add_replay_arguments, publish_table


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_replay_arguments(p)


def run(args: argparse.Namespace) -> int:
    # the replays (torch) load here, not when the parser is built: --help answers at once
    from pipeline.analysis.crashes import published_crash_table, crash_table, to_markdown

    return publish_table(
        args,
        "crashes",
        crash_table,
        to_markdown,
        by=("scale", "algorithm", "seed"),
        empty="no finished learner run with obstacles in this profile's graph",
        from_published=published_crash_table,
    )
