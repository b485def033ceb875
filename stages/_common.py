"""What the stage declarations share: the learner and reference configs, run names, and the
`after` hook that publishes each stage's recordings under results/recordings/<stage>/.

A learner run's config is a `TrainConfig` as a dict (without its seed) in which the profile
sets `steps` (env_steps or sweep_env_steps), `eval_every`, `eval_episodes`, the learner's
`learning_starts` and the scenario's `max_steps`; everything else is the paper's setting or
ours as documented in pipeline/agents/. The report labels a run from this config alone
(pipeline.report.table.labels_from_spec): algo, env.n_per_team, env.obstacles and the
ablation switches learner.action_mask, learner.death_mask, env.state_mode, hierarchy.interval.
"""

from __future__ import annotations

from pipeline.agents import ON_POLICY
from pipeline.agents.hmaddpg import HierarchyConfig
from pipeline.core.fields import dotted
from pipeline.core.io import copy_atomic
from pipeline.engine import Profile, Stage, StageContext
from pipeline.engine.spec import RunSpec
from pipeline.env import SCALES, SwarmConfig
from pipeline.report.table import ALGORITHMS
from pipeline.training.config import PretrainConfig, train_config

REFERENCES = ("expert", "random")
EPISODE_LENGTH = {"env.max_steps": "max_steps"}
"""The profile's episode length, in every config with a scenario but cross-play's (its own)."""

TRAIN = "stages.runs:train_learner"
EXPLOIT = "stages.runs:train_exploiter"
LEARNER_RUNS = (TRAIN, EXPLOIT)
"""The run functions whose runs are learner runs (exported as policies)."""
PRETRAIN = "stages.runs:pretrain_skills"
REFERENCE = "stages.runs:evaluate_reference"
COLLECT = "stages.runs:collect_results"


def learner_config(
    profile: Profile,
    algo: str,
    scale: int,
    obstacles: bool = False,
    steps_budget: str = "env_steps",
    learner: dict | None = None,
    env: dict | None = None,
    hierarchy: dict | None = None,
    ppo: dict | None = None,
) -> dict:
    """The resolved config of one learner run: `pipeline.training.config.train_config` (the
    command line's builder) with the changes given, then the profile (whose learning_starts
    is the DDPG family's: an on-policy learner learns from its first rollout)."""

    changes = {
        "env": {"n_per_team": scale, "obstacles": obstacles, **(env or {})},
        "learner": learner or {},
        "hierarchy": hierarchy or {},
        "ppo": ppo or {},
    }
    base = train_config(algo, dotted(changes)).to_dict()
    del base["seed"]  # the spec's seed
    starts = {} if algo in ON_POLICY else {"learner.learning_starts": "learning_starts"}
    return profile.apply(base, steps=steps_budget, **starts, **EPISODE_LENGTH)


def skills_config(profile: Profile, base: PretrainConfig | None = None) -> dict:
    """The resolved config of one skill-pretraining run: `base` (PretrainConfig's defaults)
    with the profile's skill budget, episode length and quality episodes."""
    return profile.apply(
        base or PretrainConfig(), steps="skill_env_steps", quality_episodes="eval_episodes", **EPISODE_LENGTH
    )


def reference_config(profile: Profile, policy: str, scale: int, obstacles: bool) -> dict:

    h = HierarchyConfig()
    base = {
        "policy": policy,
        "env": SwarmConfig(n_per_team=scale, obstacles=obstacles).to_dict(),
        "interval": h.interval,
        "fire_interrupt": h.fire_interrupt,
        "eval_episodes": 0,
    }
    return profile.apply(base, **EPISODE_LENGTH)


def run_name(algo: str, scale: int, seed: int, *tags: str) -> str:
    """hmaddpg_3v3_s0, maddpg_10v10_obstacles_s2, hmaddpg_5v5_no_death_mask_s1, ..."""
    return "_".join([algo, f"{scale}v{scale}", *tags, f"s{seed}"])


def publish_recordings(ctx: StageContext) -> None:
    """Copy each run's episode recording to results/recordings/<stage>/<run name>.rrd (a copy:
    the cache stays the only owner of the run's files)."""
    out = ctx.results / "recordings"
    for spec, rdir in ctx.runs:
        src = rdir / "eval_episode.rrd"
        if not src.exists():
            continue
        dst = out / spec.stage / f"{spec.name}.rrd"
        if dst.exists() and dst.stat().st_size == src.stat().st_size and dst.stat().st_mtime >= src.stat().st_mtime:
            continue
        copy_atomic(src, dst)


__all__ = [
    "SCALES",
    "ALGORITHMS",
    "REFERENCES",
    "TRAIN",
    "EXPLOIT",
    "LEARNER_RUNS",
    "PRETRAIN",
    "REFERENCE",
    "COLLECT",
    "learner_config",
    "reference_config",
    "run_name",
    "publish_recordings",
    "Profile",
    "Stage",
    "StageContext",
    "RunSpec",
]
