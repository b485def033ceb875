"""A finished run's final weights, played again on the evaluation episodes it was evaluated on.

The measurements the training table does not hold (`crashes`: how UAVs are lost; `masking`:
how often the high level picks an unavailable macro) replay a run's final greedy policy and
count what they need along the way. The replay must reproduce the run's last evaluation (same
weights, same episodes, same code): a mismatch raises, naming the run, so a count is never
taken from episodes other than the ones the published win rate comes from.

`publish_table` is their command: the table over the finished runs of a profile's graph,
written to results/tables/<name>.csv and .md. With `--merge` the published rows of runs the
cache does not hold are kept (the paper profile is published a part at a time, from caches
that do not outlive a session: README, "Reproduce the paper").
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from pipeline.errors import UserError

from . import HIERARCHICAL, make_learner
from . import checkpoint as ckpt
from .evaluate import evaluate, evaluate_macro
from .hmaddpg import high_view
from .hrun import low_level_of
from .train import TrainConfig


@dataclass
class FinalRun:
    """A run folder's config, its learner with the final weights, and final.pt's contents."""

    run_dir: Path
    cfg: TrainConfig
    learner: Any
    final: dict

    @property
    def hierarchical(self) -> bool:
        return self.cfg.algo in HIERARCHICAL

    def greedy(self, view):
        """The greedy actions (macros, for the hierarchy) of the final weights for a view."""
        return self.learner.act(high_view(view) if self.hierarchical else view, explore=False)

    def play(self, policy: Callable | None = None, on_step: Callable | None = None) -> dict:
        """`evaluate` (`evaluate_macro` for the hierarchy) of `policy` (default `greedy`) on the
        run's evaluation episodes, checked against its last evaluation."""
        cfg, policy = self.cfg, policy or self.greedy
        if self.hierarchical:
            h = cfg.hierarchy
            stats = evaluate_macro(cfg.env, policy, low_level_of(h.skills, h.obstacle_guard), cfg.eval_episodes,
                                   interval=h.interval, fire_interrupt=h.fire_interrupt, on_step=on_step)
        else:
            stats = evaluate(cfg.env, policy, cfg.eval_episodes, on_step=on_step)
        check_replay(self.run_dir, "final.pt", stats, self.final["table"][-1])
        return stats


def load_final(run_dir: Path) -> FinalRun:
    """The run in `run_dir` (a finished learner run: config.json and final.pt)."""
    cfg = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text()))
    final = ckpt.load(run_dir / "final.pt")
    options = {"smdp_discount": cfg.hierarchy.smdp_discount} if cfg.algo in HIERARCHICAL else {}
    learner = make_learner(cfg.algo, cfg.learner, cfg.env, cfg.seed, **options)
    learner.load_state_dict(final["learner"])
    return FinalRun(run_dir, cfg, learner, final)


def check_replay(run_dir: Path, recorded: str, stats: dict, want) -> None:
    """Raise unless the replay's win rate and red losses are those of the recorded evaluation."""
    if stats["win_rate"] != want["win_rate"] or stats["losses"] != want["losses"]:
        raise ValueError(f"{run_dir}: the replay gives win rate {stats['win_rate']} and {stats['losses']} red "
                         f"losses, {recorded}'s last evaluation {want['win_rate']} and {want['losses']}")


def add_replay_arguments(p: argparse.ArgumentParser) -> None:
    from pipeline.report.finals import add_graph_arguments
    add_graph_arguments(p)
    p.add_argument("--merge", action="store_true",
                   help="keep the published rows of the runs the cache does not hold")


def publish_table(args: argparse.Namespace, name: str, table_of: Callable, to_markdown: Callable,
                  by: tuple[str, ...], empty: str) -> int:
    """`table_of(results, keys)` over the graph of `add_replay_arguments`' options, (merged and)
    written to results/tables/<name>.csv and <name>.md, and the markdown printed."""
    from pipeline.report.finals import graph_of
    from pipeline.report.io import write_bytes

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


def merge_published(published: Path, df: pd.DataFrame, by: tuple[str, ...]) -> pd.DataFrame:
    """`df` plus the rows of the published table whose run key `df` does not hold, sorted `by`."""
    try:
        old = pd.read_csv(published)
    except (OSError, ValueError) as err:
        raise ValueError(f"--merge: cannot read {published}: {err}") from None
    if list(old.columns) != list(df.columns):
        raise ValueError(f"--merge: {published} has columns {list(old.columns)}, expected {list(df.columns)}")
    kept = old[~old["run_key"].isin(set(df["run_key"]))]
    merged = pd.concat([kept, df], ignore_index=True) if len(kept) else df
    return merged.sort_values(list(by), kind="stable", ignore_index=True)
