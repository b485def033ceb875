"""robust: h-MADDPG trained against populations of the scripted panel (issue 23), the
project's extension of the paper, kept apart from the replication.

Runs     per left-out panel member m and seed (3 seeds): the skills pretrained against the
         panel without m, and h-MADDPG 3v3 trained against the same population (`mix:`, one
         member per arena episode, pipeline.env.population); and h-MADDPG against the whole
         panel over skills pretrained against it. Everything else is train_high's setting.
Consumes nothing from the paper's stages (its own skills).
Writes   as train_high. Not in the registry of `make reproduce` yet (its runs are not
         published): `python -m pipeline reproduce --stages-module stages.robust`.
"""

from __future__ import annotations

import dataclasses

from pipeline.training.pretrain import PretrainConfig

from ._common import PRETRAIN, TRAIN, Profile, RunSpec, Stage, learner_config, publish_recordings, run_name

PANEL = ("heuristic", "pursuit", "evade", "flank", "hold", "swarm")
"""The tactical members of the panel (docs/panel.md); `random` and `idle` test sanity only."""
LOO_SEEDS = 3


def mix(members: tuple[str, ...]) -> str:
    return "mix:" + "+".join(members)


def skills_run(profile: Profile, seed: int, tag: str, enemy: str) -> RunSpec:
    base = PretrainConfig()
    cfg = dataclasses.replace(base, env=dataclasses.replace(base.env, enemy=enemy))
    config = profile.apply(cfg, steps="skill_env_steps", quality_episodes="eval_episodes")
    return STAGE.run(f"skills_{tag}_s{seed}", PRETRAIN, config, seed)


def population_run(profile: Profile, seed: int, tag: str, members: tuple[str, ...], scale: int = 3) -> RunSpec:
    """h-MADDPG against `members` over skills pretrained against them."""
    enemy = mix(members)
    config = learner_config(profile, "hmaddpg", scale, env={"enemy": enemy})
    skills = skills_run(profile, seed, tag, enemy)
    return STAGE.run(run_name("hmaddpg", scale, seed, tag), TRAIN, config, seed, inputs={"skills": skills})


def runs(profile: Profile) -> list[RunSpec]:
    seeds = profile.seeds[:LOO_SEEDS]
    loo = [
        population_run(profile, seed, f"loo_{m}", tuple(x for x in PANEL if x != m)) for m in PANEL for seed in seeds
    ]
    return loo + [population_run(profile, seed, "panel", PANEL) for seed in seeds]


STAGE = Stage("robust", "1", runs, after=publish_recordings, doc=__doc__.splitlines()[0])
ALL = [STAGE]
