"""A finished run's final weights, played again on the evaluation episodes it was evaluated on.

The measurements the training table does not hold (`crashes`: how UAVs are lost; `masking`:
how often the high level picks an unavailable macro) replay a run's final greedy policy and
count what they need along the way. The replay must reproduce the run's last evaluation (same
weights, same episodes, same code): a mismatch raises, naming the run, so a count is never
taken from episodes other than the ones the published win rate comes from.

Their command (`pipeline.cli.tables.publish_table`) writes the table over the finished runs of
a profile's graph to results/tables/<name>.csv and .md. With `--merge` the published rows of
runs the cache does not hold are kept (`merge_published`: the paper profile is published a
part at a time, from caches that do not outlive a session: docs/pipeline.md).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from pipeline.agents import make_learner
from pipeline.core import checkpoint as ckpt
from pipeline.training.collectors import MacroCollector, collector_for
from pipeline.training.config import TrainConfig
from pipeline.zoo.policy import Entry, load_policy


@dataclass
class FinalRun:
    """A run folder's config, its learner with the final weights, and final.pt's contents."""

    run_dir: Path
    cfg: TrainConfig
    learner: Any
    final: dict

    @property
    def hierarchical(self) -> bool:
        """Whether the run's learner chooses macros (its collector is the macro one)."""
        return collector_for(self.cfg.algo) is MacroCollector

    def greedy(self) -> Callable:
        """The greedy policy of the final weights (macros, for the hierarchy) for one batch of
        episodes (a recurrent learner's hidden states fresh)."""
        return collector_for(self.cfg.algo).greedy(self.learner)

    def play(
        self, policy: Callable | None = None, on_step: Callable | None = None, on_decision: Callable | None = None
    ) -> dict:
        """`policy` (default `greedy`) on the run's evaluation episodes, as its collector's
        evaluation plays them: the rollout's statistics (`pipeline.env.rollout.play`, which
        passes on the hooks), checked against the run's last evaluation."""
        stats = collector_for(self.cfg.algo).replay(self.cfg, policy or self.greedy(), on_step, on_decision)
        check_replay(self.run_dir, "final.pt", stats, self.final["table"][-1])
        return stats


def load_final(run_dir: Path) -> FinalRun:
    """The run in `run_dir` (a finished learner run: config.json and final.pt)."""
    cfg = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text()))
    final = ckpt.load(run_dir / "final.pt")
    options = collector_for(cfg.algo).learner_options(cfg)
    learner = make_learner(cfg.algo, cfg.learner_config, cfg.env, cfg.seed, **options)
    learner.load_state_dict(final["learner"])
    return FinalRun(run_dir, cfg, learner, final)


def check_replay(run_dir: Path, recorded: str, stats: dict, want) -> None:
    """Raise unless the replay's win rate and red losses are those of the recorded evaluation
    (the win rate alone where that is all it records: a published policy's source)."""
    if stats["win_rate"] != want["win_rate"] or ("losses" in want and stats["losses"] != want["losses"]):
        losses = f" and {want['losses']}" if "losses" in want else ""
        raise ValueError(
            f"{run_dir}: the replay gives win rate {stats['win_rate']} and {stats['losses']} red "
            f"losses, {recorded}'s last evaluation {want['win_rate']}{losses}"
        )


def published_key(entry: Entry) -> str:
    """A published policy's run key (its source's; a hand export has none: its hash's start)."""
    return str(entry.source.get("run_key") or entry.sha256[:16])


def published_run(entry: Entry) -> FinalRun:
    """A published policy as the run it was exported from: its config, its actor, and as the
    last evaluation the final one its source records (win, draw and loss rates)."""
    policy = load_policy(entry.path)
    final = {"env_steps": int(entry.source["env_steps"]), "table": [dict(entry.source["final"])]}
    return FinalRun(entry.path.parent, policy.config, policy.learner, final)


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
