"""The config of one learner run (`TrainConfig`), built the same way by `python -m pipeline
train` and by the stages (`stages._common.learner_config`), and of one pretraining of the
skills (`PretrainConfig`, whose loop is `pretrain.py`). No torch here: the command line builds
the flags of `train` and `pretrain` from these dataclasses."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Mapping

from pipeline.agents.configs import (
    HIERARCHICAL,
    HIGH_LEVEL_LEARNER,
    HIGH_LEVEL_PPO,
    LEARNER_NAMES,
    ON_POLICY,
    DDPGConfig,
    HierarchyConfig,
    LearnerConfig,
    PPOConfig,
)
from pipeline.core.errors import ConfigError
from pipeline.core.fields import Config, apply_overrides, bounded, check_fields, strict_init
from pipeline.env import SwarmConfig
from pipeline.env.registry import ENEMY_POLICIES


PUBLISHED_REF = re.compile(r"policy:[0-9a-f]{64}")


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
    latest_share: float = bounded(0.0, ge=0.0, le=1.0, omit_default=True)
    """Share of draws flown by the learner's latest self, its current weights greedy, from the
    first episode on (self-play, issue 34); the snapshots get what the scripted, latest and
    published shares leave. Left out of the config dict at 0, so the published league runs keep their keys."""
    published_share: float = bounded(0.0, ge=0.0, le=1.0, omit_default=True)
    """Share of draws flown by the `published` policies, one drawn by PFSP weight as the
    snapshots are, from the first episode on (issue 34)."""
    published: str = bounded("", omit_default=True)
    """The published members, `policy:<sha256>` joined by "+" (as a `mix:` names its members),
    each flying blue through the mirror over its own low level (`pipeline.zoo`)."""

    def __post_init__(self) -> None:
        check_fields(self)
        shares = self.scripted_share + self.latest_share + self.published_share
        if shares > 1.0 + 1e-12:
            raise ConfigError(
                f"LeagueConfig: scripted_share {self.scripted_share} + latest_share {self.latest_share} "
                f"+ published_share {self.published_share} exceed 1"
            )
        bad = [m for m in self.members() if not PUBLISHED_REF.fullmatch(m)]
        if bad:
            raise ConfigError(f"LeagueConfig.published must be policy:<sha256> joined by '+', got {bad[0]!r}")
        if self.published_share > 0 and not self.published:
            raise ConfigError("LeagueConfig: published_share > 0 needs published members (LeagueConfig.published)")

    def members(self) -> list[str]:
        """The published members' references, in their order."""
        return [m for m in self.published.split("+") if m] if self.published else []


@strict_init
@dataclass(frozen=True)
class TrainConfig(Config):
    """One run: a learner, a scenario, a seed and the loop's budgets."""

    algo: str = bounded("maddpg", choices=LEARNER_NAMES)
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
    """The DDPG family's hyperparameters and masking switches (i-DDPG, MADDPG, h-MADDPG); a PPO
    run leaves it at its defaults and reads `ppo`."""
    hierarchy: HierarchyConfig | None = bounded(None, omit_default=True)
    """The hierarchy's settings (skills, interval, ...): h-MADDPG only, where None means the
    defaults; None for the primitive learners, whose config dicts then have no such key (as
    before it existed)."""
    league: LeagueConfig | None = bounded(None, omit_default=True)
    """Train against a league of the scripted `env.enemy` and snapshots of the learner; None
    (the paper's setting, left out of the config dict) trains against `env.enemy` alone."""
    ppo: PPOConfig | None = bounded(None, omit_default=True)
    """The PPO family's hyperparameters and masking switches (IPPO, MAPPO, h-MAPPO; issue 36),
    where None means the defaults; None for the DDPG family, whose config dicts then have no
    such key (as before it existed)."""

    def __post_init__(self) -> None:
        check_fields(self)
        if self.algo in HIERARCHICAL and self.hierarchy is None:
            object.__setattr__(self, "hierarchy", HierarchyConfig())
        if self.algo not in HIERARCHICAL and self.hierarchy is not None:
            raise ConfigError(f"TrainConfig.hierarchy is for {HIERARCHICAL}, not {self.algo!r}")
        if self.algo in ON_POLICY:
            if self.ppo is None:
                object.__setattr__(self, "ppo", PPOConfig())
            if self.learner != DDPGConfig():
                raise ConfigError(
                    f"TrainConfig.learner holds the DDPG family's settings; {self.algo!r} is set by ppo.KEY"
                )
        elif self.ppo is not None:
            raise ConfigError(f"TrainConfig.ppo is for {ON_POLICY}, not {self.algo!r}")
        teacher = self.ppo.teacher if self.ppo is not None else ""
        if teacher and self.algo in HIERARCHICAL:
            raise ConfigError(f"TrainConfig.ppo.teacher is for the primitive learners, not {self.algo!r}")
        if teacher and teacher not in ENEMY_POLICIES:
            raise ConfigError(
                f"TrainConfig.ppo.teacher={teacher!r} is not a registered scripted team; "
                f"registered: {sorted(ENEMY_POLICIES)}"
            )

    @property
    def learner_config(self) -> LearnerConfig:
        """The settings the learner is made with: `ppo` for the PPO family, else `learner`."""
        return self.ppo if self.ppo is not None else self.learner


def train_config(
    algo: str, changes: Mapping[str, Any] | None = None, labels: Mapping[str, str] | None = None
) -> TrainConfig:
    """The `algo` run's TrainConfig: the defaults (a high level with its own, HIGH_LEVEL_LEARNER
    or HIGH_LEVEL_PPO), then `changes` by dotted key (`env.n_per_team`, `learner.lr_actor`;
    text is parsed by the field's type). An error names the key's label (`apply_overrides`)."""
    family = "ppo" if algo in ON_POLICY else "learner"
    high = HIGH_LEVEL_PPO if algo in ON_POLICY else HIGH_LEVEL_LEARNER
    base = {f"{family}.{k}": v for k, v in high.items()} if algo in HIERARCHICAL else {}
    return apply_overrides(TrainConfig(), {"algo": algo, **base, **(changes or {})}, labels)


@strict_init
@dataclass(frozen=True)
class PretrainConfig(Config):
    """One pretraining run of the five skills."""

    seed: int = bounded(0, ge=0)
    """Seeds the networks, exploration and replay sampling; the simulator gets `rng.pretrain_sim_seed(seed)`."""
    steps: int = bounded(300_000, ge=1)
    """Primitive environment steps (arena-steps) of data collection [ours]."""
    env: SwarmConfig = field(default_factory=lambda: SwarmConfig(n_per_team=3, obstacles=True))
    """The scenario the skills fly in [ours: 3v3 with obstacles, so the obstacle features vary]."""
    num_envs: int = bounded(64, ge=1, le=1_000_000)
    """Arenas stepped at once."""
    interval: int = bounded(5, ge=1, le=10_000)
    """Primitive steps a random macro is held (the hierarchy's interval)."""
    fire_interrupt: bool = True
    """Fire preempts the held macro where available, as in the hierarchy [ours]."""
    reward_form: str = bounded("delta", choices=("delta", "distance"))
    """Intrinsic reward form [ours]: "delta" trains Escape, "distance" makes an early death attractive."""
    death_penalty: float = bounded(0.0, ge=-1e6, le=1e6)
    """Added to the intrinsic reward of the step in which a UAV dies (paper: none)."""
    hidden: tuple[int, ...] = bounded((128, 128), ge=1, le=65_536)
    """Hidden widths of each macro's network (DESIGN.md: 2 x 128)."""
    lr: float = bounded(1e-3, gt=0, le=1.0)
    """Adam learning rate."""
    gamma: float = bounded(0.9, ge=0, le=1.0)
    """Discount of the intrinsic return [ours]: about ten steps, enough to turn around."""
    gamma_fire: float = bounded(0.5, ge=0, le=1.0)
    """Discount of the Fire skill [ours]: with 0.9, a shot now is worth hardly more than the
    same shot a step later (the target stays in the sector), and the learned Fire skill fired
    at only 58% of its chances."""
    chase_bonus: float = bounded(5.0, ge=-1e6, le=1e6)
    """Chase's reward when its target enters my attack sector, which ends the skill's return
    [ours; in units of one step of top-speed approach]: the paper's Chase lasts "until the
    enemy target enters the attack range, and then execute the Fire action". On distance alone
    the learned Chase closed in as fast as the scripted one but along intercept courses that
    kept the target outside the 60 deg sector."""
    chase_bearing: float = bounded(3.0, ge=-1e6, le=1e6)
    """Chase's reward also counts the decrease of |bearing of the target off my nose| / pi,
    times this [ours; a potential-based term, so it favours pointing at the target without
    changing what is worth reaching]."""
    fire_expected: bool = True
    """Fire's reward is p_kill per shot at a target in the sector, the expected hit, rather than
    the sampled hit [ours: the same optimum, without the coin's variance]."""
    batch_per_macro: int = bounded(128, ge=1, le=1_000_000)
    """Transitions of each macro per update."""
    buffer_per_macro: int = bounded(200_000, ge=1, le=1_000_000_000)
    """Replay capacity of each macro, in UAV transitions."""
    update_every: int = bounded(16, ge=1, le=1_000_000)
    """Arena-steps per gradient update [ours]."""
    learning_starts: int = bounded(5_000, ge=0)
    """Arena-steps collected before the first update."""
    tau: float = bounded(0.01, gt=0, le=1.0)
    """Soft target-network update rate."""
    eps_start: float = bounded(1.0, ge=0, le=1.0)
    eps_end: float = bounded(0.05, ge=0, le=1.0)
    eps_decay: float = bounded(0.5, ge=0, le=1.0)
    """Fraction of `steps` over which epsilon decays linearly from eps_start to eps_end."""
    grad_clip: float = bounded(10.0, gt=0, le=1e9)
    quality_episodes: int = bounded(100, ge=1, le=1_000_000)
    """Evaluation episodes of the quality report (stream 30_000 + n)."""
    threads: int = bounded(1, ge=1, le=1024)
    """torch intra-op threads."""
