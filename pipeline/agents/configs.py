"""The learners' names and configs, without torch: all that a run's config (`TrainConfig`) and
the command line (`train --help`, whose flags come from these dataclasses) need, so that
neither loads the learners. Each config belongs to the learner file that documents it and
re-exports it (`base.DDPGConfig`, `ppo.PPOConfig`, `hmaddpg.HierarchyConfig`,
`hmaddpg.HIGH_LEVEL_LEARNER`, `hmappo.HIGH_LEVEL_PPO`); the classes behind the names are
`pipeline.agents.LEARNERS` (`learners.py`, held to the names here by a test).
"""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.core.device import DEVICES, PRECISIONS
from pipeline.core.fields import Config, bounded, strict_init

LEARNER_NAMES = ("iddpg", "maddpg", "hmaddpg", "ippo", "mappo", "hmappo")
"""Every learner by the name `--algo` takes, in the order of `pipeline.agents.LEARNERS`."""
HIERARCHICAL = ("hmaddpg", "hmappo")
"""Learners that choose macros (their `collector` is "macro": a run steps them over a
MacroBatch, `pipeline.training.collectors.MacroCollector`)."""
ON_POLICY = ("ippo", "mappo", "hmappo")
"""Learners configured by a `PPOConfig` (`TrainConfig.ppo`) and trained from rollouts (their
`on_policy`)."""


@strict_init
@dataclass(frozen=True)
class DDPGConfig(Config):
    """Hyperparameters of a DDPG-family learner; defaults are the paper's (section 5.1)."""

    lr_actor: float = bounded(4e-4, gt=0, le=1.0)
    """Adam learning rate of the actor (paper)."""
    lr_critic: float = bounded(1e-3, gt=0, le=1.0)
    """Adam learning rate of the critic (paper)."""
    gamma: float = bounded(0.95, ge=0, le=1.0)
    """Discount factor (paper)."""
    batch_size: int = bounded(256, ge=1, le=1_000_000)
    """Transitions per update, each with all n red agents, so B x n critic rows (paper: 256)."""
    buffer_size: int = bounded(500_000, ge=1, le=1_000_000_000)
    """Replay capacity in transitions (arena-steps) (paper)."""
    update_every: int = bounded(100, ge=1, le=1_000_000)
    """Environment steps (arena-steps) per gradient update (paper: every 100 steps)."""
    tau: float = bounded(0.01, gt=0, le=1.0)
    """Soft target update rate [ours]."""
    hidden: tuple[int, ...] = bounded((128, 128), ge=1, le=65_536)
    """Hidden layer widths of actor and critic (paper: 2 x 128)."""
    gumbel_temperature: float = bounded(1.0, gt=0, le=1000.0)
    """Temperature of the straight-through Gumbel-softmax in the actor loss [ours]."""
    logit_reg: float = bounded(1e-3, ge=0, le=1e6)
    """Weight of the mean squared logit in the actor loss [ours, MADDPG reference code]."""
    grad_clip: float = bounded(0.5, ge=0, le=1e9)
    """Global gradient-norm clip of both networks [ours, MADDPG reference code]; 0 turns it off."""
    learning_starts: int = bounded(5_000, ge=0)
    """Environment steps collected before the first update [ours]."""
    action_mask: bool = True
    """Mask unavailable actions' logits with -inf (paper section 4.4)."""
    death_mask: bool = True
    """Zero dead agents' critic inputs and drop their actor loss (paper section 4.4)."""
    critic_on_dead: bool = True
    """Dead agents' samples still train the critic (their target is the win bonus) [ours]."""
    device: str = bounded("cpu", choices=DEVICES, omit_default=True)
    """Torch device of the networks and updates: cpu, cuda, or auto (cuda where torch sees one)
    [ours]. The command line resolves auto before a config is stored, so a run's config (and
    key) names the device its numbers came from; left out of the config dict at cpu."""
    precision: str = bounded("fp32", choices=PRECISIONS, omit_default=True)
    """fp32, or bf16: bfloat16 autocast of the forward passes' matrix products [ours, an option
    for GPUs and CPUs with AMX]; left out of the config dict at fp32."""


@strict_init
@dataclass(frozen=True)
class PPOConfig(Config):
    """Hyperparameters of a PPO learner; the defaults are the MAPPO paper's where it has one
    (its MPE and SMAC settings) and ours otherwise (docs/deviations.md)."""

    lr: float = bounded(5e-4, gt=0, le=1.0)
    """Adam learning rate of actor and value (MAPPO)."""
    adam_eps: float = bounded(1e-5, gt=0, le=1.0)
    """Adam's epsilon (MAPPO)."""
    gamma: float = bounded(0.99, ge=0, le=1.0)
    """Discount per primitive step, or per macro decision for h-MAPPO (MAPPO: 0.99)."""
    gae_lambda: float = bounded(0.95, ge=0, le=1.0)
    """GAE's lambda (MAPPO)."""
    rollout: int = bounded(64, ge=1, le=100_000)
    """Batched steps (collector calls) of every arena per update [ours: 64 arenas x 64 steps,
    4,096 arena-steps, as MAPPO's MPE batch of 128 threads x 25 steps is 3,200]."""
    epochs: int = bounded(5, ge=1, le=1000)
    """Passes over each rollout (MAPPO: 5 on SMAC's hard maps, 15 on MPE and the easy ones)."""
    minibatches: int = bounded(1, ge=1, le=100_000)
    """Shuffled parts of the rollout per pass (MAPPO: 1)."""
    clip: float = bounded(0.2, gt=0, le=10.0)
    """PPO's ratio clip, and the value clip (MAPPO)."""
    entropy_coef: float = bounded(0.01, ge=0, le=100.0)
    """Weight of the entropy bonus (MAPPO)."""
    value_coef: float = bounded(1.0, ge=0, le=1e6)
    """Weight of the value loss (MAPPO)."""
    huber_delta: float = bounded(10.0, gt=0, le=1e6)
    """Huber loss threshold of the value loss, on normalised returns (MAPPO)."""
    value_clip: bool = True
    """Clip the value change per update as the ratio is clipped (MAPPO)."""
    value_norm: bool = True
    """Normalise the value's targets by the returns' running statistics (MAPPO's ValueNorm)."""
    grad_clip: float = bounded(10.0, ge=0, le=1e9)
    """Gradient-norm clip of each network (MAPPO); 0 turns it off."""
    hidden: tuple[int, ...] = bounded((64, 64), ge=1, le=65_536)
    """Hidden layer widths of actor and value (MAPPO: 64)."""
    action_mask: bool = True
    """Unavailable actions get logit -inf: probability 0, never sampled (paper section 4.4)."""
    death_mask: bool = True
    """Dead agents' rows carry no policy or value loss (paper section 4.4; `ppo.py`'s docstring)."""
    device: str = bounded("cpu", choices=DEVICES, omit_default=True)
    """Torch device of the networks and updates: cpu, cuda or auto (resolved before a config
    is stored) [ours]; left out of the config dict at cpu."""
    recurrent: bool = bounded(False, omit_default=True)
    """A GRU policy and value (`networks.GRUNet`; MAPPO's default, Yu et al. 2022), the hidden
    state held per arena by each caller (`memory.Memory`) and trained by backpropagation through
    time (`ppo.py`'s docstring) [an option, off: feed-forward networks]; left out of the config
    dict when off."""
    recurrent_chunk: int = bounded(16, ge=1, le=100_000, omit_default=True)
    """Rows of each sequence the recurrent update backpropagates through, from the hidden state
    stored with its first row [ours: 16 divides the rollouts of 64 steps and of 16 decisions;
    MAPPO: 10]; left out of the config dict at 16."""
    teacher: str = bounded("", omit_default=True)
    """A registered scripted team (`pipeline.env.policies`, e.g. "pursuit") whose red actions
    the policy is pulled towards early in the run: kickstarting (Schmitt et al. 2018), a
    cross-entropy to the teacher's action of every live row where that action is available,
    added to the loss with a weight that falls linearly from `teacher_coef` to 0 over
    `teacher_updates` updates (`ppo.py`'s docstring) [ours, an option for the primitive
    learners, off: ""]; left out of the config dict when off."""
    teacher_coef: float = bounded(1.0, ge=0, le=1e6, omit_default=True)
    """The teacher term's weight at the first update [ours]; left out of the config dict at 1."""
    teacher_updates: int = bounded(100, ge=1, le=1_000_000_000, omit_default=True)
    """Updates over which the teacher's weight falls to 0 [ours: 100 rollouts of 4,096 arena-steps,
    about 400k env steps, two fifths of Table 1's budget]; left out of the config dict at 100."""


LearnerConfig = DDPGConfig | PPOConfig
"""The settings a learner is made with, of its family (`TrainConfig.learner_config`)."""


REWARD_MODES = ("agent", "team")

HIGH_LEVEL_LEARNER = {"logit_reg": 1e-2}
"""Where the high level's DDPGConfig differs from the defaults the primitive learners use
[ours]. The logit penalty (MADDPG reference code: 1e-3) ten times stronger keeps the macro
softmax exploratory: every h-MADDPG run starts on a plateau near 50% wins where the greedy
high level flies Cruise and Chase and never Escape, and with 1e-3 some seeds never leave it
within 1M env steps. Chosen on training seeds 10-13 (never the reported 0-4) from their
training win rate; the runs are results/studies/tuning_logit_reg.csv (docs/deviations.md)."""


@strict_init
@dataclass(frozen=True)
class HierarchyConfig(Config):
    """The hierarchy's own settings (the high level's hyperparameters are a DDPGConfig)."""

    skills: str | None = None
    """Path of the pretrained `skills.pt`; None flies the scripted low level instead [ours, for
    sanity checks and the references]."""
    interval: int = bounded(5, ge=1, le=10_000)
    """Primitive steps per macro decision, n (paper: 5)."""
    fire_interrupt: bool = True
    """A macro yields to Fire wherever Fire is available [ours]; False is the literal reading
    (a macro cannot fire before the next decision)."""
    smdp_discount: bool = False
    """Discount within and across intervals by the steps taken (`hmaddpg.py`'s docstring) [ours, off]."""
    reward: str = bounded("agent", choices=REWARD_MODES)
    """"agent": each UAV's own extrinsic reward (paper); "team": every UAV gets the team's mean
    [ours, an option: DESIGN.md's prototype collapsed to all-escape draws with per-agent reward]."""
    obstacle_guard: bool = bounded(False, omit_default=True)
    """The scripted low level's obstacle swerve overrides the skills' action wherever it applies
    and the macro's subset allows the turn (`pipeline.hierarchy.with_obstacle_guard`) [ours, an
    option, off: the pretrained skills fly about one h-MADDPG UAV in ten into an obstacle per
    episode]. Left out of the config dict when off, so the cache keys of runs made before it
    existed still hold."""


HIGH_LEVEL_PPO = {"gamma": 0.95, "rollout": 16}
"""Where the high level's PPOConfig differs from the primitive learners' defaults: the paper's
discount per macro decision (eq. 7, h-MADDPG's), and rollouts of 16 decisions of every arena
[ours: 64 arenas x 16 decisions, about 5,000 arena-steps, as a primitive rollout of 64 steps
is 4,096]."""
