"""The config of one learner run (`TrainConfig`), built the same way by `python -m pipeline
train` and by the stages (`stages._common.learner_config`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from pipeline.agents import HIERARCHICAL, LEARNERS
from pipeline.agents.base import DDPGConfig
from pipeline.agents.hmaddpg import HIGH_LEVEL_LEARNER, HierarchyConfig
from pipeline.core.errors import ConfigError
from pipeline.core.fields import Config, apply_overrides, bounded, check_fields, strict_init
from pipeline.env import SwarmConfig


@strict_init
@dataclass(frozen=True)
class LeagueConfig(Config):
    """Training against a league (DESIGN.md section 10, all [ours]): the scripted mix of
    `env.enemy` and frozen snapshots of the learner, one drawn per arena episode
    (`pipeline.training.league`)."""

    snapshot_every: int = bounded(100_000, ge=1)
    """Environment steps between snapshots of the learner joining the pool."""
    max_snapshots: int = bounded(20, ge=1, le=1000)
    """Snapshots kept; the oldest leaves when a new one joins a full pool."""
    scripted_share: float = bounded(0.5, ge=0.0, le=1.0)
    """Share of draws from the scripted mix once the pool has a snapshot (all of them before)."""
    pfsp_power: float = bounded(2.0, ge=0.0, le=100.0)
    """A snapshot's weight is (1 - p)^pfsp_power, p the learner's recent win rate against it
    (prioritised fictitious self-play); 0 draws the snapshots uniformly."""
    win_memory: float = bounded(0.98, gt=0.0, lt=1.0)
    """Decay per finished episode of a snapshot's win counts (about 1 / (1 - x) episodes remembered)."""


@strict_init
@dataclass(frozen=True)
class TrainConfig(Config):
    """One run: a learner, a scenario, a seed and the loop's budgets."""

    algo: str = bounded("maddpg", choices=tuple(LEARNERS))
    """Learner name, a key of `pipeline.agents.LEARNERS`."""
    seed: int = bounded(0, ge=0)
    """Seeds the networks, exploration and replay sampling; the simulator gets 1000 * seed + 1."""
    steps: int = bounded(1_000_000, ge=1)
    """Environment steps (arena-steps) to train for [ours]."""
    num_envs: int = bounded(64, ge=1, le=1_000_000)
    """Arenas the collector steps at once [ours]."""
    eval_every: int = bounded(25_000, ge=1)
    """Environment steps between evaluations of the greedy policy [ours]."""
    eval_episodes: int = bounded(100, ge=1, le=1_000_000)
    """Fixed evaluation episodes per evaluation (DESIGN.md section 6)."""
    ckpt_every: int = bounded(100_000, ge=1)
    """Environment steps between checkpoints [ours]."""
    threads: int = bounded(1, ge=1, le=1024)
    """torch intra-op threads (several runs share the machine's cores)."""
    record: bool = True
    """After the final evaluation, write Rerun recordings of one evaluation episode and the curves."""
    keep_checkpoint: bool = False
    """Keep ckpt/ (replay included, GBs at 10v10) after the run ends, so it can be extended."""
    env: SwarmConfig = field(default_factory=SwarmConfig)
    """The scenario (switch `state_mode="concat"` for the concatenated-observation ablation)."""
    learner: DDPGConfig = field(default_factory=DDPGConfig)
    """Learner hyperparameters and the masking switches."""
    hierarchy: HierarchyConfig | None = bounded(None, omit_default=True)
    """The hierarchy's settings (skills, interval, ...): h-MADDPG only, where None means the
    defaults; None for the primitive learners, whose config dicts then have no such key (as
    before it existed)."""
    league: LeagueConfig | None = bounded(None, omit_default=True)
    """Train against a league of the scripted `env.enemy` and snapshots of the learner; None
    (the paper's setting, left out of the config dict) trains against `env.enemy` alone."""

    def __post_init__(self) -> None:
        check_fields(self)
        if self.algo in HIERARCHICAL and self.hierarchy is None:
            object.__setattr__(self, "hierarchy", HierarchyConfig())
        if self.algo not in HIERARCHICAL and self.hierarchy is not None:
            raise ConfigError(f"TrainConfig.hierarchy is for {HIERARCHICAL}, not {self.algo!r}")


def train_config(
    algo: str, changes: Mapping[str, Any] | None = None, labels: Mapping[str, str] | None = None
) -> TrainConfig:
    """The `algo` run's TrainConfig: the defaults (h-MADDPG's high level with its own,
    HIGH_LEVEL_LEARNER), then `changes` by dotted key (`env.n_per_team`, `learner.lr_actor`;
    text is parsed by the field's type). An error names the key's label (`apply_overrides`)."""
    base = {f"learner.{k}": v for k, v in HIGH_LEVEL_LEARNER.items()} if algo in HIERARCHICAL else {}
    return apply_overrides(TrainConfig(), {"algo": algo, **base, **(changes or {})}, labels)
